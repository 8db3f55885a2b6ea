"""The physics term of fine-tuning, L_phy: how deep a training shot's transfers pass through themselves.

A transfer deforms one shot's pieces towards another shot: piece m's cage moves
by the offsets s_m sum_k z_mk B_mk (metres; s_m the piece's scale, z_m its
coefficients fitted to the counterpart, B_m the network's bases), and the
shot's piece field carries every point with it (:func:`~artiaug.compose.piece_field`),
exactly as a sample is composed. L_phy of a transfer is its average
penetration depth as validation measures it (:func:`~artiaug.validate.run.excesses`
against the shot's own contacts): over every sweep state and every starting
pose, the deepest contact beyond its allowance, averaged, as a share of the
diagonal.

Its gradient with respect to the cage offsets is exact for the contacts found:
the depth of a convex-convex contact along its normal n is
max_{x in A} n.x - min_{y in B} n.y, whose derivative is n.(dx*/do - dy*/do)
at the two support points (as in :func:`artiaug.correct.depth_gradients`),
and every rest position the field moves, piece vertex or part pivot, is
linear in the offsets, with one map for all three coordinates, x[:, d] =
x0[:, d] + L o[:, d], so the whole Jacobian is the few rows of L that the
collision pieces and pivots read (:class:`OffsetKinematics`). Where a child
turned about its hinge is turned back (``unturn``), the turn is held fixed,
as correction holds it. Pure computation besides the MuJoCo collision queries;
object frame, metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from artiaug.compose import Layout, PieceField, attach, compose, piece_field
from artiaug.correct import part_bodies, posed_parts, rest_tree
from artiaug.deform.fit import caged
from artiaug.validate import ValidateConfig
from artiaug.validate.memory import piece_model
from artiaug.validate.run import Excess, StartDepths, deepest_by_state, excesses, start_depths, sweep_states


@dataclass
class OffsetKinematics:
    """How the collision pieces and the part pivots of a layout move with the cage offsets (C, 3), C = 42 M.

    Attributes:
        pieces: per piece (V_m, 3) rest vertices at zero offsets, object frame, metres.
        piece_responses: per piece (V_m, C): a vertex moves by ``piece_responses[m] @ offsets``.
        origins: (n_parts, 3) origin of each part's top frame at zero offsets.
        origin_responses: (n_parts, C); zero for the root part, whose frame is the object frame.
        piece_part: (M,) part of each piece; ``parent`` (n_parts,) parent part (-1 for the root).
        rotations: (n_parts, 3, 3) rest rotation of each part's top frame.
    """

    pieces: list[np.ndarray]
    piece_responses: list[np.ndarray]
    origins: np.ndarray
    origin_responses: np.ndarray
    piece_part: np.ndarray
    parent: np.ndarray
    rotations: np.ndarray

    @classmethod
    def of(cls, lay: Layout, field: PieceField, batch: int = 64) -> OffsetKinematics:
        """The kinematics of ``lay`` under ``field``: its map applied to the unit offsets, ``batch`` at a
        time as the columns of one coordinate (the field and :func:`~artiaug.compose.attach` move every
        coordinate alike)."""
        m_count, v_count = field.cages.shape[:2]
        columns = m_count * v_count
        piece_responses = [np.zeros((len(h.vertices), columns)) for h in lay.pieces]
        origin_responses = np.zeros((len(lay.parts), columns))
        for first in range(0, columns, batch):
            chunk = slice(first, min(first + batch, columns))
            unit = np.zeros((columns, chunk.stop - first))
            unit[chunk] = np.eye(chunk.stop - first)
            moved = attach(lay, field.displacements(unit.reshape(m_count, v_count, -1)))
            for p, pp in enumerate(lay.parts):
                for m, rows in pp.piece_rows.items():
                    piece_responses[m][:, chunk] = moved[p][rows]
                if pp.part.joint is not None:
                    origin_responses[p, chunk] = moved[p][pp.origin_rows[pp.part.top]]
        pieces, piece_part, parent, origins, rotations = rest_tree(lay)
        return cls(pieces, piece_responses, origins, origin_responses, piece_part, parent, rotations)

    def gradients(self, pm, lay: Layout, offsets: np.ndarray, found: list[Excess]) -> np.ndarray:
        """(E, C, 3) derivative of each excess's depth with respect to the (C, 3) ``offsets``.

        A posed vertex of part c is x = A_c (v - o_c) + t_c (A_c the part's rotation from rest, t_c
        its frame origin in the state), so dx/do[i, d] = A_c e_d (dv_i - do_c_i) + dt_c/do[i, d], with
        dt_c = dt_p + A_p e_d (do_c - do_p) down the part tree (p the parent part).
        """
        import mujoco

        data = mujoco.MjData(pm.model)
        bodies = part_bodies(pm, lay)
        flat = offsets.reshape(-1, 3)
        origins = self.origins + self.origin_responses @ flat
        rest = [v + r @ flat for v, r in zip(self.pieces, self.piece_responses, strict=True)]
        out = np.zeros((len(found), flat.shape[0], 3))
        for i, e in enumerate(found):
            turn, at = posed_parts(pm.model, data, e.qpos, bodies, self.rotations)
            for side, g in ((1.0, e.contact.geoms[0]), (-1.0, e.contact.geoms[1])):
                m = int(pm.geom_piece[g])
                p = int(self.piece_part[m])
                posed = (rest[m] - origins[p]) @ turn[p].T + at[p]
                k = int(np.argmax(side * posed @ e.contact.normal))
                out[i] += side * np.outer(self.piece_responses[m][k] - self.origin_responses[p],
                                          turn[p].T @ e.contact.normal)
                c = p
                while self.parent[c] >= 0:  # the frame origin's own motion, up the tree
                    q = int(self.parent[c])
                    out[i] += side * np.outer(self.origin_responses[c] - self.origin_responses[q],
                                              turn[q].T @ e.contact.normal)
                    c = q
        return out


@dataclass
class ShotPhysics:
    """One training shot as its transfers are composed and swept.

    Attributes:
        lay: the shot's layout (give it the joint limits sampling gives it).
        field: its piece field over its pieces' cages; ``scales`` (M,) the pieces' sizes, metres
            (their normalised frames' scales, in which the bases are); ``kinematics`` the positions
            the collision work reads, per offset.
        thickness: the pieces' least thickness, metres.
        validate: the sweep settings (validation's).
        reference: the starting-pose contacts of the shot itself, which every transfer may reach.
        unturn: whether a child the deformation turns about its hinge is turned back, as in sampling.
    """

    lay: Layout
    field: PieceField
    scales: np.ndarray
    kinematics: OffsetKinematics
    thickness: float
    validate: ValidateConfig
    reference: StartDepths
    unturn: bool = False

    @classmethod
    def build(cls, lay: Layout, thickness: float, validate: ValidateConfig, blend: float = 0.03,
              hinge: float = 0.0, unturn: bool = False, wire: bool = False) -> ShotPhysics:
        """The physics of ``lay``, its pieces caged and blended as sampling blends them (``blend``,
        ``hinge``, ``wire``: see :func:`~artiaug.compose.piece_field`), plates left to their pieces'
        field: :class:`OffsetKinematics` moves every coordinate alike, which a plate's normal does not."""
        frames, _, cages = zip(*(caged(h) for h in lay.pieces), strict=True)
        field = piece_field(lay, np.stack([f.to_metres(c.vertices) for f, c in zip(frames, cages, strict=True)]),
                            cages[0].faces, blend, hinge, wire=wire)
        zero = [np.zeros_like(pp.points) for pp in lay.parts]
        reference = start_depths(piece_model(*compose(lay, zero, thickness, visuals=False),
                                             lay.piece_link).model, validate)
        return cls(lay, field, np.array([f.scale for f in frames]), OffsetKinematics.of(lay, field), thickness,
                   validate, reference, unturn)

    def energy(self, offsets: np.ndarray) -> tuple[float, np.ndarray]:
        """L_phy of the shot deformed by cage ``offsets`` (M, 42, 3), metres, a share of its diagonal,
        and its gradient (M, 42, 3), per metre of offset."""
        asset, pieces = compose(self.lay, self.field.displacements(offsets), self.thickness, visuals=False,
                                unturn=self.unturn)
        pm = piece_model(asset, pieces, self.lay.piece_link)
        deepest = deepest_by_state(excesses(pm.model, self.validate, self.reference))
        starts = len(self.reference)
        scale = 1.0 / max(sweep_states(pm.model, self.validate) + starts, 1) / self.lay.asset.bbox_diagonal()
        grad = np.zeros(offsets.shape)
        if deepest:
            grad = self.kinematics.gradients(pm, self.lay, offsets, deepest).sum(axis=0).reshape(offsets.shape)
        return scale * sum(e.new for e in deepest), scale * grad
