"""The basis network psi_theta: a piece's surface points and cage vertices -> K bases of cage-vertex displacements.

A PointNet encoder turns the piece's (normalised) surface points into one 512-d
code; a shared MLP then maps each cage vertex, with that code, to its K
displacement vectors. Inputs and outputs live in the piece's normalised frame
(centre at the origin, bounding-box diagonal 1), see :func:`normalise`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from artiaug.errors import ArtiaugError, SettingsError, check_device


@dataclass(frozen=True)
class NetworkConfig:
    """Architecture: ``bases`` K, ``bottleneck`` width of the point code, ``points`` per piece."""

    bases: int = 16
    bottleneck: int = 512
    points: int = 4096
    cage_vertices: int = 42


class BasisNetwork(nn.Module):
    """(B, N, 3) points and (B, 42, 3) cage vertices -> (B, K, 42, 3) bases."""

    def __init__(self, config: NetworkConfig = NetworkConfig()) -> None:
        super().__init__()
        self.config = config
        width = config.bottleneck
        self.encoder = nn.Sequential(
            nn.Conv1d(3, 64, 1), nn.ReLU(), nn.Conv1d(64, 128, 1), nn.ReLU(), nn.Conv1d(128, width, 1))
        self.decoder = nn.Sequential(
            nn.Linear(width + 3, 256), nn.ReLU(), nn.Linear(256, 128), nn.ReLU(), nn.Linear(128, 3 * config.bases))

    def forward(self, points: torch.Tensor, cage: torch.Tensor) -> torch.Tensor:
        return self.decode(self.encode(points), cage)

    def encode(self, points: torch.Tensor) -> torch.Tensor:
        """(B, N, 3) points -> (B, width) point codes."""
        return self.encoder(points.transpose(1, 2)).max(dim=2).values

    def decode(self, code: torch.Tensor, cage: torch.Tensor) -> torch.Tensor:
        """(B, width) point codes and (B, 42, 3) cage vertices -> (B, K, 42, 3) bases."""
        b, v, _ = cage.shape
        features = torch.cat([cage, code[:, None, :].expand(b, v, -1)], dim=2)
        out = self.decoder(features).reshape(b, v, self.config.bases, 3)
        return out.permute(0, 2, 1, 3).contiguous()

    def metadata(self) -> dict:
        """The architecture, for the checkpoint."""
        return asdict(self.config)


@dataclass(frozen=True)
class Frame:
    """A piece's normalisation: ``centre`` (3,) and ``scale`` (the bounding-box diagonal), metres."""

    centre: np.ndarray
    scale: float

    def to_unit(self, points: np.ndarray) -> np.ndarray:
        return (points - self.centre) / self.scale

    def to_metres(self, points: np.ndarray) -> np.ndarray:
        return points * self.scale + self.centre


def normalise(points: np.ndarray) -> Frame:
    """The frame that centres (N, 3) ``points`` on their bounding box and scales its diagonal to 1."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    return Frame((lo + hi) / 2, float(np.linalg.norm(hi - lo)) or 1.0)


def select_device(name: str = "auto") -> torch.device:
    """``auto``: the first CUDA device if there is one, else the CPU; otherwise the named device (``cpu``,
    ``cuda``, ``cuda:N``), which must be there."""
    check_device(name)
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise SettingsError(f"device '{name}' asked for, and torch sees no CUDA device", element="--device",
                            fix="use --device auto or cpu")
    if name.startswith("cuda:") and int(name[5:]) >= torch.cuda.device_count():
        raise SettingsError(f"device '{name}' asked for, and torch sees {torch.cuda.device_count()} CUDA device(s)",
                            element="--device", fix="use --device auto, cuda or a smaller index")
    return torch.device(name)


def save_checkpoint(path, network: BasisNetwork, record: dict) -> None:
    """Weights, architecture and a record of how they were made, loadable with ``weights_only=True``."""
    torch.save({"state": network.state_dict(), "config": network.metadata(), "record": record}, path)


def load_checkpoint(path, device: torch.device | None = None) -> tuple[BasisNetwork, dict]:
    """The network and its record from :func:`save_checkpoint` (``weights_only=True``)."""
    import pickle

    try:
        data = torch.load(path, map_location=device or "cpu", weights_only=True)
        network = BasisNetwork(NetworkConfig(**data["config"]))
        network.load_state_dict(data["state"])
    except (OSError, RuntimeError, KeyError, TypeError, pickle.UnpicklingError) as exc:
        raise ArtiaugError(f"cannot load the basis network ({exc})", path=path,
                           fix="give a checkpoint written by 'artiaug pretrain' or 'artiaug train'") from exc
    return network.to(device or "cpu"), data.get("record", {})
