"""Kinematic signatures, grouping, and link matching across the objects of a category.

A *part* is a set of links welded together by fixed joints; the part tree has
the movable joints as edges. Two objects share a kinematic signature when their
part trees are equal up to sibling order with the same joint types, and parts of
a group are matched by tree position, joint type, semantics label and, among
look-alike siblings, the position of the part in the normalised object.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from artiaug.asset import Asset


@dataclass
class Part:
    """Links that move together. ``joint`` is the movable joint above it (``None`` for the root part).

    Attributes:
        top: the link the movable joint attaches to (the root link for the root part).
        links: every link of the part, ``top`` first.
        joint_type: type of ``joint``, ``""`` for the root part.
        label: semantics label of the first labelled link (``None`` if none is labelled).
        centre: (3,) centre of the part's bounding box in the object's normalised frame
            (object bounding box mapped to [0, 1]^3); 0.5 where the part has no geometry.
        children: indices of the child parts.
    """

    top: str
    links: list[str]
    joint: str | None
    joint_type: str
    label: str | None
    centre: np.ndarray
    children: list[int] = field(default_factory=list)


def parts(asset: Asset) -> list[Part]:
    """The part tree of ``asset``, root part first, parents before children."""
    verts = asset.all_vertices()
    lo = verts.min(0) if len(verts) else np.zeros(3)
    span = np.maximum(verts.max(0) - lo, 1e-12) if len(verts) else np.ones(3)
    owner: dict[str, int] = {}
    out: list[Part] = []
    for name in asset.walk():
        joint = asset.parent_joint(name)
        if joint is None or joint.movable:
            out.append(Part(top=name, links=[name], joint=joint.name if joint else None,
                            joint_type=joint.type if joint else "", label=None, centre=np.full(3, 0.5)))
            owner[name] = len(out) - 1
            if joint is not None:
                out[owner[joint.parent]].children.append(owner[name])
        else:
            owner[name] = owner[joint.parent]
            out[owner[name]].links.append(name)
    for part in out:
        labels = [asset.links[n].label for n in part.links if asset.links[n].label]
        part.label = labels[0] if labels else None
        pv = [v.mesh.vertices for n in part.links for v in asset.links[n].visuals]
        if pv:
            pv_all = np.concatenate(pv)
            part.centre = ((pv_all.min(0) + pv_all.max(0)) / 2 - lo) / span
    return out


def _subtree(tree: list[Part], i: int) -> str:
    children = sorted(f"{tree[c].joint_type}{_subtree(tree, c)}" for c in tree[i].children)
    return "(" + ",".join(children) + ")"


def signature(asset: Asset) -> str:
    """Canonical string of the part tree with joint types, e.g. ``(revolute())`` for scissors."""
    return _subtree(parts(asset), 0)


def group_by_signature(assets: list[Asset]) -> dict[str, list[Asset]]:
    """Assets grouped by :func:`signature`, largest group first, input order within a group."""
    groups: dict[str, list[Asset]] = {}
    for a in assets:
        groups.setdefault(signature(a), []).append(a)
    return dict(sorted(groups.items(), key=lambda kv: -len(kv[1])))


def match_parts(reference: Asset, other: Asset) -> dict[int, int]:
    """Map part indices of ``reference`` to part indices of ``other`` (same signature required).

    Siblings are assigned by Hungarian matching on a cost that forbids a
    different subtree, penalises a different semantics label, and otherwise
    prefers the sibling at the nearest normalised position.
    """
    ref_tree, obj_tree = parts(reference), parts(other)
    if _subtree(ref_tree, 0) != _subtree(obj_tree, 0):
        raise ValueError(f"objects {reference.object_id} and {other.object_id} have different kinematic structures")
    mapping = {0: 0}
    queue = [(0, 0)]
    while queue:
        r, o = queue.pop(0)
        rc, oc = ref_tree[r].children, obj_tree[o].children
        if not rc:
            continue
        cost = np.zeros((len(rc), len(oc)))
        for a, i in enumerate(rc):
            for b, k in enumerate(oc):
                ri, ok = ref_tree[i], obj_tree[k]
                same = (ri.joint_type == ok.joint_type and _subtree(ref_tree, i) == _subtree(obj_tree, k))
                cost[a, b] = (0.0 if same else 1e6) + (0.0 if ri.label == ok.label else 10.0) + float(
                    np.linalg.norm(ri.centre - ok.centre))
        rows, cols = linear_sum_assignment(cost)
        for a, b in zip(rows, cols, strict=True):
            mapping[rc[a]] = oc[b]
            queue.append((rc[a], oc[b]))
    return mapping


@dataclass
class Group:
    """Objects sharing one kinematic signature, their reference and the matched parts.

    ``matches[object_id][k]`` is the top link, in that object, of the reference's part ``k``.
    """

    signature: str
    members: list[str]
    reference: str
    part_keys: list[str]
    matches: dict[str, list[str]]


def part_key(tree: list[Part], i: int) -> str:
    """Readable tree position of part ``i``: ``/revolute:leg`` style path from the root."""
    path = []
    while i != 0:
        part = tree[i]
        path.append(f"{part.joint_type}:{part.label or part.top}")
        i = next(k for k, p in enumerate(tree) if i in p.children)
    return "/" + "/".join(reversed(path))


def build_groups(assets: list[Asset]) -> list[Group]:
    """Group ``assets`` and match every member's parts to the group's reference (its first member)."""
    out = []
    for sig, members in group_by_signature(assets).items():
        reference = members[0]
        ref_tree = parts(reference)
        matches = {}
        for m in members:
            mapping = match_parts(reference, m)
            tree = parts(m)
            matches[m.object_id] = [tree[mapping[k]].top for k in range(len(ref_tree))]
        out.append(Group(signature=sig, members=[m.object_id for m in members], reference=reference.object_id,
                         part_keys=[part_key(ref_tree, k) for k in range(len(ref_tree))], matches=matches))
    return out
