"""The forward pass of :func:`models.torch_model.build_network` in numpy, for inference without torch.

Scoring only predicts, and torch's import (~3.5 s) and first call (~2.7 s) were most of a short
``adhesion score`` call's start-up (docs/scoring.md). The network is three blocks of
Conv1d + BatchNorm1d (eval: running statistics) + ReLU, global average and max pooling and a
linear head. Each batch-norm is folded into its convolution (``w' = w s``, ``b' = (b - mu) s + beta``
with ``s = gamma / sqrt(var + eps)``), and each convolution is one matrix product over the
window's patches (im2col), channels last. float32 like torch; the softmax in float64 like
:meth:`models.torch_model.CNNClassifier.predict_proba`. Agreement with torch is tested
(tests/models/test_cnn_numpy.py); it is not bit-for-bit (another summation order).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

#: torch.nn.BatchNorm1d's default eps (build_network does not change it)
BN_EPS = 1e-5
#: indices of the Conv1d layers in ``features`` (each followed by its BatchNorm1d and ReLU)
CONV_LAYERS = (0, 3, 6)
#: windows per matrix product: the patch matrix of the first convolution is ~7.5 MB for the default network,
#: so a block's layers stay in the cache (888 windows, one thread: 2048 a block 39 ms, 512 18 ms, 256 17 ms,
#: 64 20 ms, 32 34 ms; docs/scoring.md). A window's logits can change in the last bits with the size of its
#: block (the BLAS kernel that size gets), so the same windows in the same order give the same logits.
BATCH = 256
#: windows standardised at a time (float64 temporaries of ~1.5 MB for the default network's inputs)
STANDARDISE_ROWS = 128
#: the constructor parameters of :class:`models.torch_model.CNNClassifier` (tested equal to its ``get_params``)
CNN_PARAMS = ("n_channels", "width", "kernel_size", "first_stride", "max_epochs", "batch_size", "lr",
              "weight_decay", "validation_fraction", "patience", "n_threads", "random_state")


@dataclass(frozen=True)
class FoldedConv:
    """One Conv1d with its BatchNorm1d folded in, as a matrix over (input channel, tap) patches."""

    weight: np.ndarray  #: (kernel_size * in_channels, out_channels) float32, rows tap-major
    bias: np.ndarray    #: (out_channels,) float32
    kernel_size: int
    stride: int
    padding: int

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """(n, length, in_channels) -> (n, out_length, out_channels), ReLU applied."""
        n, length, channels = x.shape
        k, s, p = self.kernel_size, self.stride, self.padding
        out_len = (length + 2 * p - k) // s + 1
        padded = np.pad(x, ((0, 0), (p, p), (0, 0)))
        # channels last, a patch (k taps x all channels) is one contiguous run of memory: a fast copy
        patches = sliding_window_view(padded, k, axis=1)[:, ::s][:, :out_len].transpose(0, 1, 3, 2)
        y = patches.reshape(n * out_len, k * channels) @ self.weight
        y += self.bias
        np.maximum(y, 0.0, out=y)
        return y.reshape(n, out_len, -1)


class NumpyCNN:
    """Logits of the CNN from its state dict (``{name: array}``, names as in ``module.state_dict()``)."""

    def __init__(self, state: Mapping[str, np.ndarray], kernel_size: int, first_stride: int):
        self.convs = tuple(_fold(state, i, int(kernel_size), int(first_stride) if i == 0 else 2)
                           for i in CONV_LAYERS)
        self.head_weight = np.asarray(state["head.weight"], dtype=np.float32).T.copy()  # (4 width, classes)
        self.head_bias = np.asarray(state["head.bias"], dtype=np.float32)

    @property
    def n_channels(self) -> int:
        return self.convs[0].weight.shape[0] // self.convs[0].kernel_size  # rows: taps x channels

    def logits(self, X: np.ndarray) -> np.ndarray:
        """(n, channels, length) float32 -> (n, classes) float32."""
        out = np.empty((X.shape[0], self.head_bias.shape[0]), dtype=np.float32)
        for a in range(0, X.shape[0], BATCH):
            h = np.ascontiguousarray(np.asarray(X[a:a + BATCH], dtype=np.float32).transpose(0, 2, 1))
            for conv in self.convs:
                h = conv(h)
            pooled = np.concatenate([h.mean(axis=1), h.max(axis=1)], axis=1)
            out[a:a + BATCH] = pooled @ self.head_weight + self.head_bias
        return out

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        """Softmax of the logits in float64 [-]."""
        z = self.logits(X).astype(np.float64)
        z -= z.max(axis=1, keepdims=True)
        np.exp(z, out=z)
        return z / z.sum(axis=1, keepdims=True)


def _fold(state: Mapping[str, np.ndarray], i: int, kernel_size: int, stride: int) -> FoldedConv:
    """Conv ``features.i`` with BatchNorm ``features.(i+1)`` folded in (in float64, then float32)."""
    w = np.asarray(state[f"features.{i}.weight"], dtype=np.float64)  # (out, in, k)
    b = np.asarray(state[f"features.{i}.bias"], dtype=np.float64)
    bn = f"features.{i + 1}"
    scale = np.asarray(state[f"{bn}.weight"], dtype=np.float64) / np.sqrt(
        np.asarray(state[f"{bn}.running_var"], dtype=np.float64) + BN_EPS)
    bias = (b - np.asarray(state[f"{bn}.running_mean"], dtype=np.float64)) * scale + np.asarray(
        state[f"{bn}.bias"], dtype=np.float64)
    if w.shape[2] != kernel_size:
        raise ValueError(f"CNN weights: features.{i}.weight has kernel {w.shape[2]}, the parameters say {kernel_size}")
    folded = (w * scale[:, None, None]).transpose(2, 1, 0).reshape(-1, w.shape[0])  # rows: (tap, in channel)
    return FoldedConv(weight=np.ascontiguousarray(folded, dtype=np.float32), bias=bias.astype(np.float32),
                      kernel_size=kernel_size, stride=stride, padding=kernel_size // 2)


def channel_windows(X: np.ndarray, n_channels: int) -> np.ndarray:
    """(n, channels * length) channel-major rows -> (n, channels, length); ValueError when not a multiple."""
    if X.shape[1] % n_channels:
        raise ValueError(f"CNNClassifier: X has {X.shape[1]} columns, not a multiple of "
                         f"n_channels={n_channels} (rows are channel-major windows)")
    return X.reshape(X.shape[0], n_channels, X.shape[1] // n_channels)


def standardised(X3: np.ndarray, channel_mean: np.ndarray, channel_std: np.ndarray) -> np.ndarray:
    """Per-channel standardisation as float32; NaN (no reference) -> 0, the channel mean."""
    Z = X3 - channel_mean[None, :, None]
    Z /= channel_std[None, :, None]  # in place: the same values, one temporary less
    return np.nan_to_num(Z, nan=0.0, copy=False).astype(np.float32)


class CNNPredictor:
    """A loaded CNN that only predicts: :meth:`models.torch_model.CNNClassifier.predict_proba`'s numpy
    route (the same operations, so the same probabilities bit for bit) without scikit-learn or torch.

    Scoring loads model folders this way (``pipeline.model_io.load_model(predict_only=True)``):
    scikit-learn's import (~1.3 CPU-s, with scipy.stats) was most of a short call's start-up.
    Training, evaluation and a refit use the estimator. The input checks are those the estimator's
    ``validate_data`` makes for this model: 2-D, float64, ``n_features_in_`` columns, NaN allowed
    (the channel mean), infinity refused, a table's column names those it was fitted on.
    """

    input_kind = "raw"

    def __init__(self, params: Mapping[str, Any], classes: np.ndarray, channel_mean: np.ndarray,
                 channel_std: np.ndarray, weights: Mapping[str, np.ndarray], n_features_in: int,
                 feature_names_in: Sequence[str] | None = None, window_len: int | None = None):
        unknown = sorted(set(params) - set(CNN_PARAMS))
        if unknown:
            raise ValueError(f"unknown CNN parameter(s) {', '.join(unknown)}")
        self.params = dict(params)
        self.n_channels = int(self.params.get("n_channels", 1))
        self.classes_ = np.asarray(classes)
        self.channel_mean_ = np.asarray(channel_mean, dtype=float)
        self.channel_std_ = np.asarray(channel_std, dtype=float)
        self.n_features_in_ = int(n_features_in)
        self.window_len_ = window_len
        self.feature_names_in_ = None if feature_names_in is None else np.asarray(feature_names_in, dtype=object)
        self.numpy_net_ = NumpyCNN(weights, int(self.params.get("kernel_size", 7)),
                                   int(self.params.get("first_stride", 4)))
        if self.numpy_net_.n_channels != self.n_channels:
            raise ValueError(f"CNN weights take {self.numpy_net_.n_channels} channels, n_channels is {self.n_channels}")

    @classmethod
    def from_meta(cls, meta: Mapping[str, Any], weights: Mapping[str, np.ndarray]) -> "CNNPredictor":
        """From a model folder's ``cnn.json`` content (``pipeline.model_io``) and its state dict."""
        arrays, scalars = meta["arrays"], meta["scalars"]
        return cls(meta["params"], np.asarray(arrays["classes_"], dtype=meta["classes_dtype"]), arrays["channel_mean_"],
                   arrays["channel_std_"], weights, scalars["n_features_in_"], meta.get("feature_names_in"),
                   scalars.get("window_len_"))

    def get_params(self) -> dict[str, Any]:
        return dict(self.params)

    def _check(self, X) -> np.ndarray:
        names = getattr(X, "columns", None)
        if names is not None and self.feature_names_in_ is not None \
                and [str(c) for c in names] != [str(c) for c in self.feature_names_in_]:
            raise ValueError("CNN: the input's column names differ from those it was fitted on")
        X = np.asarray(X)
        if X.dtype.kind != "f":
            X = X.astype(np.float64)
        if X.ndim != 2:
            raise ValueError(f"CNN: expected a 2-D input (windows, values), got shape {X.shape}")
        if X.shape[1] != self.n_features_in_:
            raise ValueError(f"X has {X.shape[1]} features, but the CNN is expecting {self.n_features_in_} features")
        return X

    def _standardised(self, X: np.ndarray) -> np.ndarray:
        """:func:`standardised` of the channel windows of ``X`` (in float64, as the estimator), float32 out.

        Row block by row block: the float64 temporaries of a partition's windows (~10 MB) no longer leave
        the cache between the passes; elementwise, so the same values as one call over all rows.
        """
        out = np.empty((X.shape[0], self.n_channels, X.shape[1] // self.n_channels), dtype=np.float32)
        for a in range(0, X.shape[0], STANDARDISE_ROWS):
            x = np.asarray(X[a:a + STANDARDISE_ROWS], dtype=np.float64)
            if np.isinf(x).any():
                raise ValueError("CNN: input contains infinity")
            out[a:a + STANDARDISE_ROWS] = standardised(channel_windows(x, self.n_channels), self.channel_mean_,
                                                       self.channel_std_)
        return out

    def predict_proba(self, X) -> np.ndarray:
        """Softmax class probabilities, columns in ``classes_`` order [-]."""
        X = self._check(X)
        channel_windows(X[:0], self.n_channels)  # a column count that is not a multiple: the error up front
        return self.numpy_net_.predict_proba(self._standardised(X))

    def predict(self, X) -> np.ndarray:
        """Most probable class of each window."""
        return self.classes_[np.argmax(self.predict_proba(X), axis=1)]
