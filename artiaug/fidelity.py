"""How faithfully a sample keeps the form of each moving part of its reference: pure computation.

A sample's visual meshes are its reference's with the vertices moved (same
topology, same order), so each part can be compared vertex for vertex.

- **Distortion**: what of a part's deformation no affine map explains. The
  least-squares affine map from the reference part's vertices to the sample's
  absorbs any stretch, shear, turn or shift (a wider bucket's wider handle);
  the root mean square of what is left, over the sample part's bounding-box
  diagonal, is 0 for a part deformed affinely and grows with bends, kinks and
  waves (a wire handle gone wavy, a leg bent in two).
- **Gap**: how far a moving part left its joint. For each revolute joint, the
  distance from the joint's axis to the nearest vertex of the child part, in
  the sample less that in the reference (0 if not farther), over the sample's
  diagonal: a handle whose end left its ear on the rim has a gap.
- **Wire proportions** (:func:`wire_form`): a wire-like part's size against its parent's and its
  aspect (a handle's arch height over its width); a sample's are held to the range its shots'
  span, widened by :data:`WIRE_MARGIN` (:class:`WireRange`).
- **Form limits**: how much of either the shots themselves imply. Deformed
  towards each other shot by its fitted coefficients, a reference's parts
  take that shot's form, with its own bends; a sample whose part is more
  distorted than every such reconstruction of the shots, or whose joint gap
  is wider than theirs and than the validation tolerance, left the range of
  forms the shots span (a wire handle kinked or gone wavy, an end off its ear).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from artiaug.asset import Asset
from artiaug.ingest import parts


def _part_vertices(asset: Asset, links: list[str]) -> np.ndarray:
    """(N, 3) the visual vertices of ``links``, in link then visual order; object frame at rest, metres."""
    chunks = [v.mesh.vertices for name in links for v in asset.links[name].visuals]
    return np.concatenate(chunks) if chunks else np.zeros((0, 3))


def part_distortion(reference: Asset, sample: Asset) -> dict[str, float]:
    """Top link of each moving part -> its non-affine distortion (share of the part's diagonal, see
    the module docstring); parts with fewer than 4 visual vertices are left out.

    ``sample`` must have ``reference``'s links and visual meshes (vertices moved, topology kept).
    """
    out = {}
    for part in parts(reference)[1:]:
        before, after = _part_vertices(reference, part.links), _part_vertices(sample, part.links)
        if len(before) < 4 or before.shape != after.shape:
            continue
        design = np.c_[before, np.ones(len(before))]
        fit, *_ = np.linalg.lstsq(design, after, rcond=None)
        residual = after - design @ fit
        size = float(np.linalg.norm(np.ptp(after, axis=0)))
        out[part.top] = float(np.sqrt((residual**2).sum(axis=1).mean()) / max(size, 1e-12))
    return out


def _axis_distance(asset: Asset, joint_name: str, vertices: np.ndarray) -> float:
    """Metres: the least distance from (N, 3) ``vertices`` to the axis line of joint ``joint_name`` at rest."""
    joint = asset.joint(joint_name)
    frame = asset.link_transforms()[joint.child]
    point, direction = frame[:3, 3], frame[:3, :3] @ joint.axis
    direction = direction / max(float(np.linalg.norm(direction)), 1e-12)
    rel = vertices - point
    return float(np.linalg.norm(rel - np.outer(rel @ direction, direction), axis=1).min())


def joint_gaps(reference: Asset, sample: Asset) -> dict[str, float]:
    """Revolute joint -> how much farther its child part's nearest vertex lies from the joint axis in
    ``sample`` than in ``reference``, as a share of the sample's diagonal (0: no farther)."""
    out = {}
    diagonal = max(sample.bbox_diagonal(), 1e-12)
    for part in parts(reference)[1:]:
        if part.joint_type != "revolute":
            continue
        before, after = _part_vertices(reference, part.links), _part_vertices(sample, part.links)
        if not len(before) or before.shape != after.shape:
            continue
        gap = _axis_distance(sample, part.joint, after) - _axis_distance(reference, part.joint, before)
        out[part.joint] = max(gap, 0.0) / diagonal
    return out


@dataclass(frozen=True)
class FormLimits:
    """The most distortion and joint gap a sample of one reference may show (see the module docstring).

    Attributes:
        distortion: top link of each moving part -> the largest distortion of any reconstruction of
            the shots from the reference (share of the part's diagonal).
        gaps: revolute joint -> the largest gap of any reconstruction, or the tolerance where larger
            (share of the diagonal).
    """

    distortion: dict[str, float] = field(default_factory=dict)
    gaps: dict[str, float] = field(default_factory=dict)

    @classmethod
    def of(cls, reference: Asset, reconstructions: list[Asset], tolerance: float) -> FormLimits:
        """The limits the ``reconstructions`` of the shots from ``reference`` set; a gap within
        ``tolerance`` (share of the diagonal, validation's) is never held against a sample."""
        distortion: dict[str, float] = {}
        gaps: dict[str, float] = {j.name: tolerance for j in reference.joints if j.type == "revolute"}
        for asset in reconstructions:
            for name, value in part_distortion(reference, asset).items():
                distortion[name] = max(distortion.get(name, 0.0), value)
            for name, value in joint_gaps(reference, asset).items():
                gaps[name] = max(gaps.get(name, tolerance), value)
        return cls(distortion, gaps)

    def beyond(self, distortion: dict[str, float], gaps: dict[str, float]) -> list[str]:
        """What of a sample's ``distortion`` and ``gaps`` exceeds the limits, one phrase each (empty: none)."""
        out = [f"{name} distortion {value:.3f} beyond the shots' {self.distortion[name]:.3f}"
               for name, value in distortion.items() if name in self.distortion and value > self.distortion[name]]
        out += [f"{name} gap {value:.3f} beyond {self.gaps[name]:.3f}"
                for name, value in gaps.items() if name in self.gaps and value > self.gaps[name]]
        return out


WIRE_MARGIN = 0.1
"""How far, as a share of each end, a sample's wire proportions may lie outside the range of its shots'."""


def wire_form(wire: np.ndarray, parent: np.ndarray) -> np.ndarray:
    """(2,) the proportions of a wire-like part with (N, 3) vertices ``wire`` on a parent part with (M, 3)
    vertices ``parent`` (metres, one frame): the wire's largest principal spread (root mean square
    distance from its centroid along its principal axis) over the parent's, and its second over its
    largest. Both are unchanged by a turn of the wire about its hinge."""
    spread = np.linalg.svd(wire - wire.mean(axis=0), compute_uv=False)
    up = np.linalg.svd(parent - parent.mean(axis=0), compute_uv=False)[0]
    size = spread[0] / np.sqrt(len(wire))
    return np.array([size / max(up / np.sqrt(len(parent)), 1e-12), spread[1] / max(spread[0], 1e-12)])


def asset_wire_form(asset: Asset, links: list[str], parent_links: list[str]) -> np.ndarray:
    """:func:`wire_form` of the wire-like part of ``links`` on the part of ``parent_links`` in ``asset``."""
    return wire_form(_part_vertices(asset, links), _part_vertices(asset, parent_links))


@dataclass(frozen=True)
class WireRange:
    """The proportions (:func:`wire_form`) a sample's wire-like part may have: (2,) ``lower`` and ``upper``."""

    lower: np.ndarray
    upper: np.ndarray

    @classmethod
    def of(cls, forms: np.ndarray, margin: float = WIRE_MARGIN) -> WireRange:
        """The range of (S, 2) shots' ``forms``, each end widened by ``margin`` of itself."""
        return cls(forms.min(axis=0) * (1.0 - margin), forms.max(axis=0) * (1.0 + margin))

    def holds(self, form: np.ndarray) -> bool:
        return bool(np.all(form >= self.lower) and np.all(form <= self.upper))
