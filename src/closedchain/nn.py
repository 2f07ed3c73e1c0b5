"""A three-layer feed-forward net trained online by back-propagation (docs/model.md §7, paper eqs. 19-23).

    a = W1 [X; 1],   S = 0.9 (2 / (1 + exp(-a)) - 1),   y = W2 [S; 1],   tau_NN = tau_s y

Hidden units are bipolar sigmoids limited to +-0.9; the outputs are linear. One update per sample, with
eps = delta_tau / tau_s the output error:

    W2 += eta eps [S; 1]^T
    W1 += eta ((W2[:, :n_H]^T eps) * S'(a)) [X; 1]^T,    S'(a) = 1.8 l (1 - l),  l = 1 / (1 + exp(-a)),

both gradient steps on 0.5 |t - y|^2 for the target t = y + eps (W2 taken before its own update).
"""

from __future__ import annotations

import json
import math
import zipfile
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ._jit import kernel


class Weights(NamedTuple):
    """Net weights; the last column of each multiplies the bias input 1.

    Attributes:
        W1: (n_hidden, n_in + 1) input-to-hidden weights [-].
        W2: (n_out, n_hidden + 1) hidden-to-output weights [-].
    """

    W1: np.ndarray
    W2: np.ndarray


def initial_weights(n_in: int, n_hidden: int, n_out: int, *, seed: int = 0, init_range: float = 1.0) -> Weights:
    """W1 uniform in [-init_range, init_range] from one call of numpy.random.default_rng(seed), C order; W2 = 0."""
    rng = np.random.default_rng(seed)
    W1 = rng.uniform(-init_range, init_range, size=(n_hidden, n_in + 1))
    return Weights(W1, np.zeros((n_out, n_hidden + 1)))


@kernel
def forward(W1, W2, X, a, S, y):
    """Evaluate the net at X; fills the hidden pre-activation a, the hidden output S and the output y."""
    n_h, n_in1 = W1.shape
    n_in = n_in1 - 1
    for i in range(n_h):
        acc = W1[i, n_in]
        for j in range(n_in):
            acc += W1[i, j] * X[j]
        a[i] = acc
        S[i] = 0.9 * (2.0 / (1.0 + math.exp(-acc)) - 1.0)
    for o in range(W2.shape[0]):
        acc = W2[o, n_h]
        for i in range(n_h):
            acc += W2[o, i] * S[i]
        y[o] = acc


@kernel
def backprop_at(W1, W2, X, a, S, eps, eta, back):
    """One back-propagation step at inputs X with output error eps (n_out,), in place on W1 and W2, from the
    hidden layer at X as :func:`forward` left it with the current weights (a, S); back: (n_hidden,) work."""
    n_h, n_in1 = W1.shape
    n_in = n_in1 - 1
    for i in range(n_h):
        acc = 0.0
        for o in range(W2.shape[0]):
            acc += W2[o, i] * eps[o]
        ell = 1.0 / (1.0 + math.exp(-a[i]))
        back[i] = acc * 1.8 * ell * (1.0 - ell)
    for o in range(W2.shape[0]):
        for i in range(n_h):
            W2[o, i] += eta * eps[o] * S[i]
        W2[o, n_h] += eta * eps[o]
    for i in range(n_h):
        for j in range(n_in):
            W1[i, j] += eta * back[i] * X[j]
        W1[i, n_in] += eta * back[i]


@kernel(allocates=True)
def backprop_step(W1, W2, X, eps, eta):
    """One back-propagation step at inputs X with output error eps (n_out,), in place on W1 and W2."""
    n_h = W1.shape[0]
    a = np.empty(n_h)
    S = np.empty(n_h)
    y = np.empty(W2.shape[0])
    forward(W1, W2, X, a, S, y)
    backprop_at(W1, W2, X, a, S, eps, eta, np.empty(n_h))


def save_weights(path: Path, weights: Weights, meta: dict) -> None:
    """Write weights and a description of the net (inputs, sizes, output scale) to an .npz file."""
    path = Path(path)
    with open(path, "wb") as fh:
        np.savez(fh, W1=weights.W1, W2=weights.W2, meta=np.array(json.dumps(meta, sort_keys=True)))


def load_weights(path: Path) -> tuple[Weights, dict]:
    """Read weights written by :func:`save_weights`; raise ValueError for a file that is not one."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"controller.nn.weights: file {str(path)!r} does not exist")
    try:
        with np.load(path, allow_pickle=False) as data:
            W1 = np.array(data["W1"], dtype=float)
            W2 = np.array(data["W2"], dtype=float)
            meta = json.loads(str(data["meta"]))
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ValueError(f"controller.nn.weights: {path} is not a closedchain weights file ({exc})") from None
    for name, w in (("W1", W1), ("W2", W2)):
        if not np.all(np.isfinite(w)):
            raise ValueError(f"controller.nn.weights: {path}: {np.count_nonzero(~np.isfinite(w))} of the {w.size} "
                             f"weights in {name} are not finite (NaN or infinity); a net needs finite weights (the "
                             "weights of a run that diverged cannot start another)")
    return Weights(W1, W2), meta
