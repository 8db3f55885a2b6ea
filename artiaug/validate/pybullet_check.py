"""Loading an asset in PyBullet (DIRECT mode, no display) and checking its joints survived."""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys
from contextlib import contextmanager
from pathlib import Path

from artiaug.io.urdf import parse_xml, read_joints
from artiaug.validate.report import Check, limit_mismatch


@contextmanager
def _quiet_stdout():
    """PyBullet's C code prints to file descriptor 1; keep it off the CLI's output."""
    libc = ctypes.CDLL(ctypes.util.find_library("c"))
    sys.stdout.flush()
    saved = os.dup(1)
    with open(os.devnull, "w") as null:
        os.dup2(null.fileno(), 1)
        try:
            yield
        finally:
            libc.fflush(ctypes.c_void_p.in_dll(libc, "stdout"))
            os.dup2(saved, 1)
            os.close(saved)


def load_pybullet(urdf: Path, steps: int = 100) -> Check:
    """Load ``urdf`` with a fixed base, compare joint names, types and limits to the file, step it."""
    with _quiet_stdout():
        import pybullet as p

    expected = {j.name: j for j in read_joints(parse_xml(urdf), urdf)}
    types = {p.JOINT_REVOLUTE: ("revolute", "continuous"), p.JOINT_PRISMATIC: ("prismatic",),
             p.JOINT_FIXED: ("fixed",)}
    with _quiet_stdout():
        client = p.connect(p.DIRECT)
    try:
        with _quiet_stdout():
            body = p.loadURDF(str(urdf), useFixedBase=True, physicsClientId=client)
        if body < 0:
            return Check("load_pybullet", False, "loadURDF failed")
        problems = []
        count = p.getNumJoints(body, physicsClientId=client)
        if count != len(expected):
            problems.append(f"{count} joints loaded, {len(expected)} in the file")
        for i in range(count):
            info = p.getJointInfo(body, i, physicsClientId=client)
            name, jtype, lower, upper = info[1].decode(), info[2], info[8], info[9]
            joint = expected.get(name)
            if joint is None:
                problems.append(f"unexpected joint '{name}'")
                continue
            if joint.type not in types.get(jtype, ()):
                problems.append(f"joint '{name}' loaded as type {jtype}, file says {joint.type}")
            if joint.limited and (mismatch := limit_mismatch(joint, lower, upper, 1e-6)):
                problems.append(mismatch)
        for _ in range(steps):
            p.stepSimulation(physicsClientId=client)
        detail = "; ".join(problems) if problems else f"{count} joints, limits match, {steps} steps"
        return Check("load_pybullet", not problems, detail)
    finally:
        p.disconnect(physicsClientId=client)
