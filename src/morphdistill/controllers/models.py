"""The paper's three controller models as float64 torch modules.

Every model ends in sigmoid + 0.6, so outputs are target-length ratios in (0.6, 1.6) directly.
(The authors' networks output sigmoid - 0.4 and relied on gym-era evogym adding +1; evogym 2.x
no longer does: docs/paper-facts.md, section 4.1.)
"""

from __future__ import annotations

import math
import re

import torch
from torch import nn

from morphdistill.names import WIDE_KIND

GLOBAL_OBS = 201  # 25 cells x 8 features + time
TOKEN_FEATURES = 9  # 8 cell features + time
LOCAL_OBS = 73  # 3x3 neighbourhood x 8 features + time
N_CELLS = 25
ACTION_OFFSET = 0.6


def _squash(x: torch.Tensor) -> torch.Tensor:
    return torch.sigmoid(x) + ACTION_OFFSET


class GlobalFC(nn.Module):
    """Global FC: Linear(201, 32) - ReLU - Linear(32, 25) - sigmoid + 0.6. 7,289 parameters.

    Input (N, 201), output (N, 25): one action slot per cell, row-major.
    """

    def __init__(self, hidden: int = 32) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(GLOBAL_OBS, hidden), nn.ReLU(), nn.Linear(hidden, N_CELLS)
        )

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return _squash(self.net(obs))


class ModularFC(nn.Module):
    """Modular FC: 73 - 32 - 64 - 32 - 1 with ReLU, sigmoid + 0.6. 6,593 parameters.

    Input (M, 73) local views, one row per active voxel; output (M, 1).
    """

    def __init__(self) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(LOCAL_OBS, 32),
            nn.ReLU(),
            nn.Linear(32, 64),
            nn.ReLU(),
            nn.Linear(64, 32),
            nn.ReLU(),
            nn.Linear(32, 1),
        )

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return _squash(self.net(obs))


def sinusoidal_positions(n: int, d: int) -> torch.Tensor:
    """The fixed (n, d) sinusoidal positional encoding of Vaswani et al. (base 10000)."""
    pos = torch.arange(n, dtype=torch.float64).unsqueeze(1)
    div = torch.exp(torch.arange(0, d, 2, dtype=torch.float64) * (-math.log(10000.0) / d))
    pe = torch.zeros(n, d, dtype=torch.float64)
    pe[:, 0::2] = torch.sin(pos * div)
    pe[:, 1::2] = torch.cos(pos * div)
    return pe


class GlobalTx(nn.Module):
    """Global Tx: tokens (N, 25, 9) -> Linear(9, 64) x 8 + fixed sinusoidal positions -> 4 post-norm
    encoder layers (8 heads, feed-forward 256, ReLU, no dropout, no mask) -> Linear(64, 1) per token
    -> sigmoid + 0.6, output (N, 25). 200,641 parameters."""

    def __init__(self, d_model: int = 64, heads: int = 8, layers: int = 4, ff: int = 256) -> None:
        super().__init__()
        self.d_model = d_model
        self.embed = nn.Linear(TOKEN_FEATURES, d_model)
        # A buffer, not a parameter: fixed, and excluded from the flat-parameter view.
        self.register_buffer("positions", sinusoidal_positions(N_CELLS, d_model), persistent=False)
        layer = nn.TransformerEncoderLayer(
            d_model, heads, dim_feedforward=ff, dropout=0.0, batch_first=True
        )
        self.encoder = nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)
        self.head = nn.Linear(d_model, 1)

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        x = self.embed(tokens) * math.sqrt(self.d_model) + self.positions
        return _squash(self.head(self.encoder(x)).squeeze(-1))


class GlobalMLP(nn.Module):
    """A wider / deeper Global FC student: 201 - (width x depth, ReLU) - 25 - sigmoid + 0.6.

    Kind name `global_fc_w{width}_d{depth}` (`wide_kind`); input and output as Global FC, so it
    runs on any body and in `evaluate`, `assess` and `unseen` like the other students.
    """

    def __init__(self, width: int = 32, depth: int = 1) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        size = GLOBAL_OBS
        for _ in range(depth):
            layers += [nn.Linear(size, width), nn.ReLU()]
            size = width
        layers.append(nn.Linear(size, N_CELLS))
        self.net = nn.Sequential(*layers)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return _squash(self.net(obs))


_WIDE = re.compile(WIDE_KIND)


def parse_wide(kind: str) -> tuple[int, int] | None:
    """(width, depth) of a `global_fc_w{W}_d{D}` kind (1 <= W <= 9999, 1 <= D <= 8), else None."""
    m = _WIDE.match(kind)
    return (int(m.group(1)), int(m.group(2))) if m else None


def wide_kind(width: int, depth: int) -> str:
    """The kind name of a wider / deeper Global FC."""
    return f"global_fc_w{int(width)}_d{int(depth)}"


def is_global(kind: str) -> bool:
    """Whether `kind` maps the global observation (201,) to 25 slots (global_fc and its wider /
    deeper variants)."""
    return kind == "global_fc" or parse_wide(kind) is not None


MODELS: dict[str, type[nn.Module]] = {
    "global_fc": GlobalFC,
    "modular_fc": ModularFC,
    "global_tx": GlobalTx,
}
KINDS = tuple(MODELS)
