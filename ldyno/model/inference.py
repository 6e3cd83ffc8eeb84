"""Attention at inference: one frame pair → an (M, N) score grid that sums to 1 over the cells.

Frames of any size are resized (area interpolation) to the checkpoint's model input, so a 752×480
EuRoC frame and the 384×240 network input both work; the cell grid then maps onto the frame
proportionally (cell (i, j) covers rows i·H/M … (i+1)·H/M and columns j·W/N … (j+1)·W/N). A frame whose
aspect ratio differs from the model input by more than ``MAX_ASPECT_MISMATCH`` would be distorted by
that resize: the network then runs at an input of about the same area with the frame's aspect ratio
(``ModelConfig.input_size_for``; the convolutions, the attention and the position encoding take any grid),
on a grid of other M×N, and says so once.
"""

from __future__ import annotations

import logging
import time
import warnings
from collections import deque
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import torch

from ldyno.errors import InputError
from ldyno.model.checkpoint import load_checkpoint, model_from_checkpoint
from ldyno.model.config import ModelConfig, check_score_rule
from ldyno.model.net import LdynoNet

log = logging.getLogger(__name__)


def resize_frame(img: np.ndarray, width: int, height: int) -> np.ndarray:
    """uint8 H×W frame → uint8 height×width (area interpolation; identity when already that size): what the
    network sees, in run and in training alike."""
    import cv2
    if img.shape == (height, width):
        return img
    return cv2.resize(img, (width, height), interpolation=cv2.INTER_AREA)


def neighbourhood_min(scores: np.ndarray) -> np.ndarray:
    """Each cell's minimum over its 3×3 neighbourhood (itself included; the border cells over the neighbours they
    have). (M, N) → (M, N)."""
    s = np.asarray(scores, dtype=np.float64)
    p = np.pad(s, 1, mode="edge")
    M, N = s.shape
    return np.min([p[i:i + M, j:j + N] for i in range(3) for j in range(3)], axis=0)


class ScoreFilter:
    """The scores of a sequence's frames, filtered across time and space (``run`` and the validation metric alike).

    1. ``smoothing`` in [0, 1): exponential moving average ``e_t = (1 − a)·raw_t + a·e_{t−1}`` (0 = none);
    2. ``min_frames`` ≥ 1: each cell's minimum of ``e`` over the last ``min_frames`` frames (1 = none), so a cell
       that looked inconsistent in one of them stays out of the mask. A moving object's low scores move with it;
       the minimum covers the cells it has just left, where an average lags behind it and lets them back in;
    3. ``neighbour_min`` in [0, 1]: ``(1 − w)·m + w·min_3×3(m)`` of that minimum ``m`` (0 = none): a cell next to a
       low one ranks lower. The grid's cells are about 31 px wide, so a moving object's border cells hold part of
       the object beside static texture and score between the two;
    4. normalised to sum to 1.
    """

    def __init__(self, smoothing: float = 0.0, min_frames: int = 1, neighbour_min: float = 0.0,
                 source: str = "attention"):
        check_score_rule(smoothing, min_frames, neighbour_min,
                         ("attention smoothing", "attention min_frames", "attention neighbour_min"), source)
        self.smoothing = smoothing
        self.min_frames = min_frames
        self.neighbour_min = neighbour_min
        self._prev: np.ndarray | None = None
        self._recent: deque = deque(maxlen=min_frames)

    def reset(self) -> None:
        """Forget the past (start of a new sequence)."""
        self._prev = None
        self._recent.clear()

    def __call__(self, raw: np.ndarray) -> np.ndarray:
        """Next frame's raw scores (M, N) → filtered scores (M, N) float64 summing to 1."""
        e = np.asarray(raw, dtype=np.float64)
        if self.smoothing > 0 and self._prev is not None and self._prev.shape == e.shape:
            e = (1 - self.smoothing) * e + self.smoothing * self._prev
        e = e / e.sum()
        self._prev = e
        out = e
        if self.min_frames > 1:
            if self._recent and self._recent[-1].shape != e.shape:
                self._recent.clear()
            self._recent.append(e)
            out = np.min(np.stack(self._recent), axis=0) if len(self._recent) > 1 else e
            out = out / out.sum()
        if self.neighbour_min > 0:
            w = self.neighbour_min
            out = (1 - w) * out + w * neighbourhood_min(out)
            out = out / out.sum()
        return out


class _Encode(torch.nn.Module):
    """``LdynoNet.features.encode`` as a module of its own (to be traced). img (B, 1, H, W) → (B, c, H/4, W/4)."""

    def __init__(self, net: LdynoNet):
        super().__init__()
        self.net = net

    def forward(self, img: torch.Tensor) -> torch.Tensor:
        return self.net.features.encode(img)


class _Scores(torch.nn.Module):
    """The attention scores of an encoded pair: ``LdynoNet.attend_encoded``'s first output (to be traced; the
    descriptor it also computes, which only PoseNet reads, is not an output of the trace). f0, f1 (B, c, H/4, W/4)
    → scores (B, M, N)."""

    def __init__(self, net: LdynoNet):
        super().__init__()
        self.net = net

    def forward(self, f0: torch.Tensor, f1: torch.Tensor) -> torch.Tensor:
        return self.net.attend_encoded(f0, f1)[0]


def _traced(net: LdynoNet, img: torch.Tensor) -> tuple[torch.jit.ScriptModule, torch.jit.ScriptModule]:
    """(encode, scores) of ``net`` traced with TorchScript at ``img``'s size (B, 1, H, W): the same kernels on the
    same inputs as the eager modules (the same numbers, bit for bit; tests/unit/test_model.py), but each call runs in
    C++ with the GIL released. Eager, every one of the forward pass's ~100 operators takes the GIL back, and beside
    the run's other busy thread that tripled a pass (6.6 → 38 ms wall; traced 12 ms). Traced per input size: the
    grid, and with it the position encoding, is fixed in the trace. torch 2.13 marks ``torch.jit.trace`` deprecated
    (for ``torch.compile`` / ``torch.export``, which compile C++ at the first call or run in Python again); it works
    as before, and that warning is not passed on to users."""
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore", torch.jit.TracerWarning)   # the grid-size test: constant at this size
        warnings.filterwarnings("ignore", r".*torch\.jit\.trace", DeprecationWarning)
        enc = torch.jit.trace(_Encode(net).eval(), (img,), check_trace=False)
        f = enc(img)
        return enc, torch.jit.trace(_Scores(net).eval(), (f, f), check_trace=False)


class AttentionScorer:
    """Score grids from a trained LdynoNet (FeatureNet + AttentionNet only; PoseNet is not run).

    ``smoothing`` / ``min_frames`` / ``neighbour_min``: the :class:`ScoreFilter` applied across consecutive calls
    (defaults: none). :meth:`score_frame` feeds a sequence frame by frame and pairs each frame with the one ``pair_gap``
    frames before it (the model's config). Call :meth:`reset` between sequences. ``trace``: run the network traced
    with TorchScript (:func:`_traced`; the same scores, bit for bit, with the GIL released during each pass: what
    ``run`` uses); the model's weights must not change after the first call then.
    """

    def __init__(self, model: LdynoNet, *, device: str = "cpu", threads: int | None = None, smoothing: float = 0.0,
                 min_frames: int = 1, neighbour_min: float = 0.0, source: str = "model", trace: bool = False):
        self.filter = ScoreFilter(smoothing, min_frames, neighbour_min, source)
        self.trace = trace
        self._nets: dict = {}            # input (H, W) → traced (encode, scores), with trace
        self.model = model.to(device).eval()
        self.config: ModelConfig = model.cfg
        self.device = torch.device(device)
        self.threads = threads
        self.source = source
        self._history: deque = deque(maxlen=self.config.pair_gap)   # the last pair_gap (frame, encoded frame)s
        self._told: set = set()          # input sizes other than the trained one already logged

    @classmethod
    def from_checkpoint(cls, path: str | Path, device: str = "cpu", threads: int | None = None,
                        smoothing: float = 0.0, min_frames: int = 1, neighbour_min: float = 0.0,
                        expected: ModelConfig | None = None, trace: bool = False) -> "AttentionScorer":
        """Load ``path`` (InputError when missing / not a checkpoint / weights that do not fit / a model config
        other than ``expected``, naming the differing keys)."""
        ckpt = load_checkpoint(path)
        return cls(model_from_checkpoint(ckpt, path, expected), device=device, threads=threads,
                   smoothing=smoothing, min_frames=min_frames, neighbour_min=neighbour_min, source=str(path),
                   trace=trace)

    @property
    def grid_shape(self) -> tuple[int, int]:
        """(M, N): rows and columns of the score grid on frames of the model input's aspect ratio."""
        return self.config.grid_shape

    def grid_for(self, frame_hw: tuple[int, int]) -> tuple[int, int]:
        """(M, N) of the score grid on frames of ``frame_hw`` (H, W) (``ModelConfig.input_size_for``)."""
        return self.config.grid_for(frame_hw)

    def _input_size(self, img: np.ndarray) -> tuple[int, int]:
        """(width, height) the network runs at on ``img``; says once when that is not the trained input size."""
        size = self.config.input_size_for(img.shape)
        c = self.config
        if size != (c.input_width, c.input_height) and size not in self._told:
            self._told.add(size)
            log.warning("%s: frames are %dx%d, not of the model input's aspect ratio (%dx%d): attention runs at "
                        "%dx%d (%dx%d cells); a checkpoint trained on frames of this shape fits them better",
                        self.source, img.shape[1], img.shape[0], c.input_width, c.input_height, size[0], size[1],
                        size[1] // c.stride, size[0] // c.stride)
        return size

    def reset(self) -> None:
        """Forget the filter's state and the frame history (start of a new sequence)."""
        self.filter.reset()
        self._history.clear()

    def score_frame(self, img: np.ndarray) -> np.ndarray:
        """Attention of the next frame of a sequence, paired with the frame ``pair_gap`` calls before it (the
        oldest one seen so far near the start; the frame itself on the first call). (M, N), sums to 1.
        Each frame is resized and encoded once (it is the first image of a later pair too): the same scores as
        :meth:`scores` of the pair, bit for bit, at one encoder pass per frame instead of two (``LdynoNet.attend``,
        which encodes both images as one batch, agrees to float rounding)."""
        self._check(img, "frame")
        prev, prev_enc = self._history[0] if self._history else (img, None)
        self._check_same_size(prev, img)
        small = resize_frame(img, *self._input_size(img))
        with self._torch_threads():
            x = self._tensor(small)
            encode, scores = self._networks(x)
            enc = encode(x)
            s = scores(enc if prev_enc is None else prev_enc, enc)
        self._history.append((img, enc))
        return self.filter(s[0].double().cpu().numpy())

    def _networks(self, x: torch.Tensor):
        """(encode, scores) callables for the network input ``x`` (1, 1, H, W): traced (one trace per input size)
        with ``trace``, else the eager modules."""
        if not self.trace:
            return self.model.features.encode, lambda f0, f1: self.model.attend_encoded(f0, f1)[0]
        key = tuple(x.shape[-2:])
        if key not in self._nets:
            self._nets[key] = _traced(self.model, x)
        return self._nets[key]

    def _check(self, img: np.ndarray, name: str) -> None:
        if not isinstance(img, np.ndarray) or img.dtype != np.uint8 or img.ndim != 2:
            raise InputError(f"{name} must be a uint8 H×W grayscale image, got "
                             f"{getattr(img, 'dtype', type(img))} {getattr(img, 'shape', '')}", self.source)
        h, w = img.shape
        if h < self.config.stride or w < self.config.stride:
            raise InputError(f"{name} is {w}x{h}: smaller than one {self.config.stride}-pixel cell", self.source)

    def _check_same_size(self, prev_img: np.ndarray, img: np.ndarray) -> None:
        if prev_img.shape != img.shape:
            raise InputError(f"frame is {img.shape[1]}x{img.shape[0]} but the previous frame is "
                             f"{prev_img.shape[1]}x{prev_img.shape[0]}", self.source)

    def scores(self, prev_img: np.ndarray, img: np.ndarray) -> np.ndarray:
        """Attention of the pair (previous frame, this frame): (M, N) float64, ≥ 0, summing to 1."""
        self._check(prev_img, "previous frame")
        self._check(img, "frame")
        self._check_same_size(prev_img, img)
        size = self._input_size(img)
        with self._torch_threads():    # each image encoded on its own, as score_frame does: the same numbers
            x0, x1 = (self._tensor(resize_frame(i, *size)) for i in (prev_img, img))
            encode, scores = self._networks(x1)
            s = scores(encode(x0), encode(x1))
        return self.filter(s[0].double().cpu().numpy())

    def _tensor(self, small: np.ndarray) -> torch.Tensor:
        """uint8 (H, W) network input → float (1, 1, H, W) in [0, 1] on the model's device."""
        return torch.from_numpy(small).to(self.device).float().div_(255.0)[None, None]

    @contextmanager
    def _torch_threads(self):
        """Inference on ``self.threads`` torch threads. Switching the count is expensive (the OpenMP pool is rebuilt:
        ~25 ms per call here), so it only switches when it differs; callers that score many frames set it once
        (run_sequence does)."""
        old = torch.get_num_threads()
        switch = self.threads is not None and self.threads != old
        if switch:
            torch.set_num_threads(self.threads)
        try:
            with torch.inference_mode():
                yield
        finally:
            if switch:
                torch.set_num_threads(old)


def benchmark(threads: int = 1, n: int = 50, checkpoint: str | Path | None = None, warmup: int = 5,
              frame_hw: tuple[int, int] = (480, 752), seed: int = 0) -> dict[str, float]:
    """Median / min / max ms per frame of a sequence, :meth:`AttentionScorer.score_frame` (resize included; what
    ``run`` pays per frame: one encoder pass, then the pair's fusion and attention), on ``threads`` CPU threads, for
    random ``frame_hw`` frames; the default model config when ``checkpoint`` is None (same cost as trained)."""
    torch.manual_seed(seed)
    scorer = (AttentionScorer.from_checkpoint(checkpoint, threads=threads, trace=True) if checkpoint is not None
              else AttentionScorer(LdynoNet(ModelConfig()), threads=threads, trace=True))
    rng = np.random.default_rng(seed)
    frames = [rng.integers(0, 256, frame_hw, dtype=np.uint8) for _ in range(2)]
    times = []
    for i in range(warmup + n):
        t0 = time.perf_counter()
        scorer.score_frame(frames[i % 2])
        if i >= warmup:
            times.append((time.perf_counter() - t0) * 1e3)
    return {"ms": float(np.median(times)), "ms_min": float(np.min(times)), "ms_max": float(np.max(times)),
            "threads": threads, "n": n}


def predict_relative_poses(checkpoint: str | Path, frames: np.ndarray, window: int | None = None,
                           device: str = "cpu") -> np.ndarray:
    """PoseNet's relative camera poses for every consecutive pair of ``frames``.

    frames: (F, H, W) uint8, consecutive frames (any size of the model input's aspect ratio; resized).
    window: frames per LSTM window (default: the training window stored in the checkpoint, else 5); the
        sequence is cut into windows that share their end frames, so every pair is predicted exactly once.
    returns: (F−1, 6) float64 ``[t, so3 log]`` of ``T_cam_k_cam_k+1`` (DESIGN 6-vector).
    """
    ckpt = load_checkpoint(checkpoint)
    model = model_from_checkpoint(ckpt, checkpoint).to(device).eval()
    c = model.cfg
    if window is None:
        window = int((ckpt.get("train_config") or {}).get("window", 5))
    if window < 2:
        raise InputError(f"window must be at least 2 frames, got {window}", checkpoint)
    frames = np.asarray(frames)
    if frames.ndim != 3 or frames.dtype != np.uint8 or len(frames) < 2:
        raise InputError(f"frames must be (F≥2, H, W) uint8, got {frames.dtype} {frames.shape}", checkpoint)
    g = c.pair_gap
    if len(frames) <= g:
        raise InputError(f"{len(frames)} frames hold no pair {g} frames apart (model.pair_gap)", checkpoint)
    size = c.input_size_for(frames.shape[1:])      # the frames' aspect ratio kept (ModelConfig.input_size_for)
    small = np.stack([resize_frame(f, *size) for f in frames])
    out = np.zeros((len(frames) - g, 6))
    with torch.inference_mode():
        for r in range(g):
            sub = small[r::g]                                   # frames r, r+g, r+2g, …
            for s in range(0, len(sub) - 1, window - 1):
                e = min(s + window, len(sub))
                x = torch.from_numpy(sub[s:e]).to(device).float().div_(255.0)[None]   # (1, W, H, W_img)
                out[r + g * s: r + g * (e - 1): g] = model(x).pose[0].double().cpu().numpy()
    return out
