"""A small MS-TCN (Abu Farha and Gall, CVPR 2019), offline or causal, its loss, training and streaming.

Each stage: a 1x1 convolution in, ``layers`` dilated residual layers (kernel 3, dilation 2**i, ReLU, 1x1
convolution, dropout, residual add), a 1x1 convolution out to the classes; every stage after the first
reads the softmax of the one before. Outputs are multiplied by the padding mask after every layer
(the first stage's input projection too), so a padded batch computes for each sequence what the
sequence alone would, with zeros beyond its ends.

A causal model pads its dilated convolutions on the left only (2 * dilation zeros): the output at step t
depends on steps <= t. ``Streaming`` runs such a model one step at a time with the last ``2 * dilation``
inputs of every layer kept, so a step costs the same however long the sequence has run, and equals
(to float rounding) the model's output at that step over the whole sequence.

Loss (the paper's), summed over the stages: cross-entropy on the labelled steps plus ``smoothing`` times
the mean over classes and valid step pairs of ``min((log p_t - log p_{t-1})**2, tau**2)``, the previous
step's log-probabilities detached.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

IGNORE = -100
"""The target of a step without a label (cross-entropy ignores it)."""


class DilatedResidual(nn.Module):
    """A dilated convolution (kernel 3) as one matrix product over the three shifted copies of the input
    (the same arithmetic as ``Conv1d``, which on a CPU takes a slow path for dilated kernels), ReLU, a 1x1
    convolution, dropout, the residual."""

    def __init__(self, dilation: int, channels: int, dropout: float, causal: bool) -> None:
        super().__init__()
        self.dilation = dilation
        self.causal = causal
        self.conv = nn.Linear(3 * channels, channels)
        """Weights of the taps at t - 2d, t - d, t (causal) or t - d, t, t + d (offline), side by side."""
        self.pointwise = nn.Linear(channels, channels)
        self.dropout = dropout

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        d, steps = self.dilation, x.shape[1]
        padded = F.pad(x, (0, 0, 2 * d, 0) if self.causal else (0, 0, d, d))
        taps = torch.cat([padded[:, i * d : i * d + steps] for i in range(3)], dim=2)
        out = self.pointwise(F.relu(self.conv(taps)))
        if self.training and self.dropout:
            # nn.Dropout's element-wise Bernoulli draw was the costliest operation of a CPU step; a
            # uniform draw against the rate is the same dropout at a third of the cost.
            out = out * (torch.rand_like(out) >= self.dropout) * (1 / (1 - self.dropout))
        return (x + out) * mask


class Stage(nn.Module):
    def __init__(
        self, in_dim: int, classes: int, layers: int, channels: int, dropout: float, causal: bool
    ) -> None:
        super().__init__()
        self.input = nn.Linear(in_dim, channels)
        self.layers = nn.ModuleList(DilatedResidual(2**i, channels, dropout, causal) for i in range(layers))
        self.output = nn.Linear(channels, classes)

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        h = self.input(x) * mask
        for layer in self.layers:
            h = layer(h, mask)
        return self.output(h) * mask


class MSTCN(nn.Module):
    """(B, T, in_dim) features and (B, T, 1) mask -> (stages, B, T, classes) logits.

    Time runs along dimension 1 and channels along the last, so that every 1x1 convolution is a plain
    matrix product (``nn.Linear``)."""

    def __init__(
        self,
        in_dim: int,
        classes: int,
        stages: int = 3,
        layers: int = 8,
        channels: int = 32,
        dropout: float = 0.5,
        causal: bool = False,
    ) -> None:
        super().__init__()
        self.causal = causal
        self.config = {
            "in_dim": in_dim,
            "classes": classes,
            "stages": stages,
            "layers": layers,
            "channels": channels,
            "dropout": dropout,
            "causal": causal,
        }
        self.stages = nn.ModuleList(
            Stage(in_dim if i == 0 else classes, classes, layers, channels, dropout, causal)
            for i in range(stages)
        )

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        out = self.stages[0](x, mask)
        outputs = [out]
        for stage in self.stages[1:]:
            out = stage(F.softmax(out, dim=2) * mask, mask)
            outputs.append(out)
        return torch.stack(outputs)


def loss(
    outputs: torch.Tensor, targets: torch.Tensor, mask: torch.Tensor, smoothing: float, tau: float
) -> torch.Tensor:
    """The MS-TCN loss of (stages, B, T, C) logits against (B, T) targets (``IGNORE`` where unlabelled)."""
    classes = outputs.shape[3]
    pairs = mask[:, 1:]
    total = outputs.new_zeros(())
    for logits in outputs:
        total = total + F.cross_entropy(logits.flatten(0, 1), targets.flatten(), ignore_index=IGNORE)
        log_p = F.log_softmax(logits, dim=2)
        squared = (log_p[:, 1:] - log_p.detach()[:, :-1]) ** 2
        truncated = torch.clamp(squared, max=tau**2) * pairs
        total = total + smoothing * truncated.sum() / (classes * pairs.sum()).clamp(min=1)
    return total


def _batch(
    sequences: Sequence[np.ndarray], targets: Sequence[np.ndarray] | None = None
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
    """Sequences (T_i, D) padded to (B, T_max, D) with the (B, T_max, 1) mask and (B, T_max) targets."""
    longest = max(len(s) for s in sequences)
    x = torch.zeros(len(sequences), longest, sequences[0].shape[1])
    mask = torch.zeros(len(sequences), longest, 1)
    y = None if targets is None else torch.full((len(sequences), longest), IGNORE, dtype=torch.long)
    for i, sequence in enumerate(sequences):
        x[i, : len(sequence)] = torch.from_numpy(np.asarray(sequence, dtype=np.float32))
        mask[i, : len(sequence)] = 1
        if y is not None:
            y[i, : len(sequence)] = torch.from_numpy(np.asarray(targets[i], dtype=np.int64))
    return x, mask, y


def fit(
    sequences: Sequence[np.ndarray],
    targets: Sequence[np.ndarray],
    classes: int,
    *,
    causal: bool,
    stages: int,
    layers: int,
    channels: int,
    dropout: float,
    epochs: int,
    lr: float,
    batch_size: int,
    smoothing: float,
    tau: float,
    seed: int,
) -> MSTCN:
    """A model trained on standardised (T_i, D) sequences and their (T_i,) class indices (``IGNORE``
    where unlabelled): Adam, trials shuffled every epoch from ``seed``, ``batch_size`` trials a step."""
    torch.manual_seed(seed)
    order = np.random.default_rng(seed)
    model = MSTCN(sequences[0].shape[1], classes, stages, layers, channels, dropout, causal)
    optimiser = torch.optim.Adam(model.parameters(), lr=lr, fused=True)
    model.train()
    for _ in range(epochs):
        shuffled = order.permutation(len(sequences))
        for start in range(0, len(shuffled), batch_size):
            chosen = shuffled[start : start + batch_size]
            x, mask, y = _batch([sequences[i] for i in chosen], [targets[i] for i in chosen])
            optimiser.zero_grad(set_to_none=True)
            loss(model(x, mask), y, mask, smoothing, tau).backward()
            optimiser.step()
    return model.eval()


@torch.inference_mode()
def predict(model: MSTCN, sequence: np.ndarray) -> np.ndarray:
    """The last stage's class probabilities, (T, classes) float32, of one standardised sequence."""
    x, mask, _ = _batch([sequence])
    return F.softmax(model.eval()(x, mask)[-1, 0], dim=1).numpy()


def build(config: dict, state: dict[str, torch.Tensor]) -> MSTCN:
    """A model from its ``config`` and state dict (as a model file holds them)."""
    model = MSTCN(**config)
    model.load_state_dict(state)
    return model.eval()


class Streaming:
    """A causal ``MSTCN`` stepped one input at a time: ``step(x)`` -> the last stage's probabilities.

    Every dilated layer keeps its last ``2 * dilation`` inputs (zeros before the first step, as the
    left padding), so memory and time per step are bounded by the receptive field, not the past.
    """

    def __init__(self, model: MSTCN) -> None:
        if not model.causal:
            raise ValueError("only a causal model can run online")
        self.model = model.eval()
        channels = model.config["channels"]
        self.history = [
            [
                deque([torch.zeros(channels)] * (2 * layer.dilation), maxlen=2 * layer.dilation)
                for layer in s.layers
            ]
            for s in model.stages
        ]

    @torch.inference_mode()
    def step(self, x: np.ndarray) -> np.ndarray:
        """One standardised input (D,) -> (classes,) probabilities at this step."""
        values = torch.from_numpy(np.asarray(x, dtype=np.float32))
        for stage, history in zip(self.model.stages, self.history, strict=True):
            h = stage.input(values)
            for layer, past in zip(stage.layers, history, strict=True):
                taps = torch.cat([past[0], past[layer.dilation], h])  # steps t - 2d, t - d, t
                out = layer.pointwise(F.relu(layer.conv(taps)))
                past.append(h)
                h = h + out
            values = F.softmax(stage.output(h), dim=0)
        return values.numpy()
