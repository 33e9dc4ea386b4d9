"""The learned filter: a GRU carried across the whole episode that predicts the de-pointing correction
(degrees) over the Kalman tracker's posterior (output 0 = the tracker), and its safe storage.

Stored as ``filter.safetensors`` (the weights) and ``filter.json`` (architecture, input normalisation,
the scenario and the training record): no pickle anywhere, so loading runs no code.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ..errors import UserInputError

WEIGHTS_FILE = "filter.safetensors"
META_FILE = "filter.json"
FORMAT = 1


class LearnedFilter(nn.Module):
    """Normalised inputs (F) -> GRU (hidden, layers) -> MLP -> correction (d), degrees.

    The last layer starts at zero, so an untrained filter is the tracker; ``target_scale_deg`` scales the
    output so the network works in units of the typical tracker error."""

    def __init__(self, n_features: int, dims: int, hidden: int = 64, layers: int = 1,
                 feature_mean=None, feature_std=None, target_scale_deg: float = 1.0):
        super().__init__()
        self.n_features, self.dims, self.hidden, self.layers = int(n_features), int(dims), int(hidden), int(layers)
        mean = torch.zeros(n_features) if feature_mean is None else torch.as_tensor(feature_mean, dtype=torch.float32)
        std = torch.ones(n_features) if feature_std is None else torch.as_tensor(feature_std, dtype=torch.float32)
        self.register_buffer("feature_mean", mean.clone())
        self.register_buffer("feature_std", std.clone())
        self.register_buffer("target_scale", torch.tensor(float(target_scale_deg)))
        self.gru = nn.GRU(n_features, hidden, num_layers=layers, batch_first=True)
        self.head = nn.Sequential(nn.Linear(hidden + n_features, hidden), nn.Tanh(), nn.Linear(hidden, dims))
        nn.init.zeros_(self.head[-1].weight)
        nn.init.zeros_(self.head[-1].bias)

    def forward(self, features: torch.Tensor, state: torch.Tensor | None = None):
        """features (B, T, F) -> (correction (B, T, d) degrees, state (layers, B, hidden))."""
        x = ((features - self.feature_mean) / self.feature_std).clamp(-20.0, 20.0)
        h, state = self.gru(x, state)
        # the step's own inputs beside the state: the innovation acts at once, the GRU adds the history
        return self.head(torch.cat([h, x], dim=-1)) * self.target_scale, state

    @torch.no_grad()
    def correct_episodes(self, features: np.ndarray, batch: int = 256) -> np.ndarray:
        """The corrections (n, T, d), degrees, of whole episodes (n, T, F), state carried from step 0."""
        self.eval()
        out = []
        for b in range(0, len(features), batch):
            y, _ = self(torch.as_tensor(features[b:b + batch], dtype=torch.float32))
            out.append(y.numpy())
        return np.concatenate(out)

    def architecture(self) -> dict:
        return {"n_features": self.n_features, "dims": self.dims, "hidden": self.hidden, "layers": self.layers}


def save_filter(model: LearnedFilter, folder: Path, meta: dict) -> None:
    """``folder``/filter.safetensors + filter.json (``meta``: scenario, features, training record)."""
    from safetensors.torch import save_file

    folder.mkdir(parents=True, exist_ok=True)
    save_file({k: v.detach().contiguous() for k, v in model.state_dict().items()}, str(folder / WEIGHTS_FILE))
    record = {"format": FORMAT, "architecture": model.architecture(), **meta}
    (folder / META_FILE).write_text(json.dumps(record, indent=2))


def load_filter(folder: str | Path) -> tuple[LearnedFilter, dict]:
    """The filter saved in ``folder`` and its JSON record; UserInputError naming what is wrong."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    folder = Path(folder)
    if not folder.is_dir():
        raise UserInputError(f"learned filter folder {str(folder)!r} does not exist (depoint filter train --out)")
    for name in (WEIGHTS_FILE, META_FILE):
        if not (folder / name).is_file():
            raise UserInputError(f"{folder}: no {name} (not a learned filter folder: depoint filter train --out)")
    try:
        meta = json.loads((folder / META_FILE).read_text())
        arch = meta["architecture"]
        model = LearnedFilter(int(arch["n_features"]), int(arch["dims"]), int(arch["hidden"]), int(arch["layers"]))
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise UserInputError(f"{folder / META_FILE}: not a learned filter record ({exc!r})") from exc
    try:
        tensors = load_file(str(folder / WEIGHTS_FILE))
    except (SafetensorError, OSError) as exc:
        raise UserInputError(f"{folder / WEIGHTS_FILE}: not a safetensors file ({exc})") from exc
    expected = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    got = {k: tuple(v.shape) for k, v in tensors.items()}
    if got != expected:
        wrong = sorted(k for k in expected.keys() | got.keys() if expected.get(k) != got.get(k))
        raise UserInputError(f"{folder / WEIGHTS_FILE}: tensors {wrong} do not match the architecture in "
                             f"{META_FILE} ({ {k: got.get(k) for k in wrong} } vs { {k: expected.get(k) for k in wrong} })")
    model.load_state_dict(tensors)
    model.eval()
    return model, meta
