"""The exception family of artiaug.

Every error that bad input, a bad configuration or a failed write can cause is an
:class:`ArtiaugError`. Messages name the file, the element and what to do; the CLI
prints them as one line and exits non-zero.
"""

from __future__ import annotations

import math
from pathlib import Path


class ArtiaugError(Exception):
    """Base of every error artiaug raises on purpose."""

    def __init__(self, message: str, *, path: Path | str | None = None, element: str | None = None,
                 fix: str | None = None) -> None:
        self.path = Path(path) if path is not None else None
        self.element = element
        self.fix = fix
        parts = []
        if path is not None:
            parts.append(f"{path}")
        if element:
            parts.append(element)
        head = ": ".join(parts)
        text = f"{head}: {message}" if head else message
        if fix:
            text = f"{text} ({fix})"
        super().__init__(text)


class UrdfError(ArtiaugError):
    """A URDF that cannot be parsed or describes an invalid kinematic tree."""


class MeshError(ArtiaugError):
    """A mesh file that is missing, empty, non-finite, degenerate or outside its object folder."""


class DatasetError(ArtiaugError):
    """A dataset folder, object folder or category that cannot be used."""


class ExportError(ArtiaugError):
    """An asset that cannot be written."""


class ValidationError(ArtiaugError):
    """A simulator check that could not be run at all (a failed check is a report, not an error)."""


class SettingsError(ArtiaugError):
    """A setting or option whose value cannot be used (not finite, out of range, of another kind)."""


def check_number(value: float, name: str, *, above: float | None = None, at_least: float | None = None,
                 below: float | None = None, at_most: float | None = None) -> None:
    """Raise :class:`SettingsError` naming setting ``name`` (its option ``--name``) unless ``value`` is
    finite and within the bounds given (``above``/``below`` exclusive, ``at_least``/``at_most`` inclusive)."""
    bounds = [f"> {above:g}" if above is not None else "", f">= {at_least:g}" if at_least is not None else "",
              f"< {below:g}" if below is not None else "", f"<= {at_most:g}" if at_most is not None else ""]
    wanted = " and ".join(b for b in bounds if b)
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value) and (
        (above is None or value > above) and (at_least is None or value >= at_least)
        and (below is None or value < below) and (at_most is None or value <= at_most))
    if not ok:
        raise SettingsError(f"{name} = {value!r} cannot be used", element=f"{name} (--{name.replace('_', '-')})",
                            fix=f"use a finite number {wanted}" if wanted else "use a finite number")


MAX_SEED = 2**32 - 1
"""The largest seed every random generator the stages seed (NumPy, torch, CoACD) takes."""


def check_seed(value: int, name: str = "seed") -> None:
    """Raise :class:`SettingsError` naming ``name`` (its option ``--name``) unless ``value`` is an integer
    from 0 to :data:`MAX_SEED`."""
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= MAX_SEED:
        raise SettingsError(f"{name} = {value!r} cannot be used", element=f"{name} (--{name.replace('_', '-')})",
                            fix=f"use an integer from 0 to {MAX_SEED}")


def check_device(name: str) -> None:
    """Raise :class:`SettingsError` unless ``name`` is a device the stages take: ``auto``, ``cpu``, ``cuda``
    or ``cuda:N`` (whether it is there is the business of whoever selects it)."""
    index = name[5:] if name.startswith("cuda:") else "0"
    if name not in ("auto", "cpu", "cuda") and not (name.startswith("cuda:") and index.isdigit()):
        raise SettingsError(f"device '{name}' cannot be used", element="--device", fix="use auto, cpu, cuda or cuda:N")
