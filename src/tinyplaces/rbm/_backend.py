"""Array backends for RBM training: NumPy (default) and PyTorch (CPU or CUDA).

The training loop in :mod:`tinyplaces.rbm._base` is written once against the small set
of operations below; each backend implements them on its own arrays. Every operation
writes into a buffer allocated once per ``fit`` so that an epoch allocates nothing and
runs close to the time of its matrix products.

The NumPy backend does every product with NumPy's own BLAS (``np.matmul`` into
preallocated buffers): SciPy bundles a second OpenBLAS whose GEMMs were measured 15-40%
slower on these shapes here, and alternating between two BLAS thread pools costs more.

Importing this module never imports torch; :func:`get_backend` imports it on demand.
"""

import os
import warnings

import numpy as np

from tinyplaces.exceptions import InputError

__all__ = ["get_backend", "NumpyBackend", "TorchBackend"]

# up to this many rows, a product goes row by row (NumpyBackend.affine)
_ROWS_APART = 3
# the warnings given once a process (a recognizer's fit trains a dozen RBMs)
_warned = {"bfloat16": False}


class NumpyBackend:
    """Operations on NumPy arrays, in place where that saves a pass over memory."""

    name = "numpy"

    def __init__(self, dtype):
        self.dtype = np.dtype(dtype)
        self._buffers = {}   # scratch arrays, allocated once per shape

    # conversion -------------------------------------------------------------------------
    def asarray(self, x):
        """``x`` on the backend, without a copy where possible (read-only use)."""
        return np.ascontiguousarray(x, dtype=self.dtype)

    def copy(self, x):
        """A private, writable copy of ``x`` on the backend."""
        return np.array(x, dtype=self.dtype, order="C", copy=True)

    def copy_weights(self, x):
        """A private copy of a weight matrix W (n_hidden, n_visible) for training, stored
        transposed (Fortran order): OpenBLAS's products ``v W^T`` (two a batch), ``h W``
        and ``H^T V`` then took 1,606 us a batch against 1,661 in C order (768 -> 256,
        batch 100, thread CPU, 15 rounds). Element-wise work is the same in either order
        when W, its velocity and the scratch share it."""
        return np.array(x, dtype=self.dtype, order="F", copy=True)

    def to_numpy(self, x):
        return np.asarray(x)

    def empty(self, shape):
        return np.empty(shape, dtype=self.dtype)

    def generator(self, seed):
        # SFC64: a small chaotic generator, good quality, and the fastest NumPy bit
        # generator for the float32 uniforms of the hidden samples (~40% faster than PCG64)
        return np.random.Generator(np.random.SFC64(seed))

    # random numbers ---------------------------------------------------------------------
    def uniform_(self, gen, out):
        gen.random(out=out, dtype=self.dtype)
        return out

    def normal_(self, gen, out):
        gen.standard_normal(out=out, dtype=self.dtype)
        return out

    # element-wise -----------------------------------------------------------------------
    def index_array(self, idx):
        return idx

    def take_rows(self, X, idx, out):
        np.take(X, idx, axis=0, out=out)
        return out

    def sigmoid_(self, x):
        """``x <- 1 / (1 + exp(-x)) = (1 + tanh(x / 2)) / 2``: NumPy's tanh is
        vectorised (SIMD) and about five times faster than ``scipy.special.expit``."""
        np.multiply(x, 0.5, out=x)
        np.tanh(x, out=x)
        np.multiply(x, 0.5, out=x)
        np.add(x, 0.5, out=x)
        return x

    def bernoulli_(self, gen, p, out, scratch):
        """``out = (U < p)`` as 0/1 floats, U uniform, ``scratch`` a buffer like ``p``."""
        gen.random(out=scratch, dtype=self.dtype)
        np.less(scratch, p, out=out)  # 1.0 where U < p, else 0.0 (bool cast to float)
        return out

    def _scratch(self, key, shape, like=None):
        """A buffer of ``shape`` kept under ``key``, in the memory order of ``like``."""
        order = "F" if like is not None and not like.flags.c_contiguous else "C"
        buf = self._buffers.get(key)
        if buf is None or buf.shape != shape or (order == "F") != (
                not buf.flags.c_contiguous):
            buf = self._buffers[key] = np.empty(shape, dtype=self.dtype, order=order)
        return buf

    def matmul(self, a, b, out):
        """``out <- a @ b`` (NumPy's BLAS; ``a``/``b`` may be transposed views)."""
        return np.matmul(a, b, out=out)

    def affine(self, x, w, bias, out):
        """``out <- x @ w + bias`` (bias broadcast over rows). Two or three rows (a frame
        and its rotated copy, coded for the novelty statistics) go one matrix-vector
        product each: OpenBLAS's GEMM of so few rows took 2-3x as long as that
        (``benchmarks/bench_predict.py``, DEVELOPERS.md)."""
        if x.ndim == 2 and 2 <= x.shape[0] <= _ROWS_APART:
            for row, out_row in zip(x, out, strict=True):
                np.matmul(row, w, out=out_row)
        else:
            np.matmul(x, w, out=out)
        np.add(out, bias, out=out)
        return out

    def momentum_step_(self, W, dW, H, V, alpha, mu, decay, l1=0.0):
        """One momentum step of the weights, in place; H (m, p), V (m, q), W, dW (p, q)::

            dW <- mu dW + alpha H^T V - decay W - l1 sign(W);   W <- W + dW

        ``alpha`` scales the small operand ``H`` before the product. The product lands
        in one scratch buffer, which then holds ``decay W``: three W-sized arrays in
        all, which stay in the core's cache between batches (a second scratch array
        cost 3-4% of an epoch). NumPy cannot fuse the five passes over W that remain;
        a numba kernel fusing them into one gained only 2-3% more (measured) and
        would cost its import and compilation (1-3 s) per process.
        """
        h_scaled = np.multiply(H, alpha, out=self._scratch("gemm_a", H.shape))
        prod = np.matmul(h_scaled.T, V, out=self._scratch("gemm_c", W.shape, like=W))
        if mu != 1:
            np.multiply(dW, mu, out=dW)
        np.add(dW, prod, out=dW)
        if decay:
            np.multiply(W, decay, out=prod)
            np.subtract(dW, prod, out=dW)
        if l1:
            np.sign(W, out=prod)
            np.multiply(prod, l1, out=prod)
            np.subtract(dW, prod, out=dW)
        np.add(W, dW, out=W)
        return W

    def track_weights(self, W):
        """A no-op: the NumPy backend's products read W itself (see TorchBackend)."""

    def axpy_(self, y, x, a):
        """``y <- y + a * x`` in place."""
        if a == 1:
            return np.add(y, x, out=y)
        ax = np.multiply(x, a, out=self._scratch(("axpy", x.shape), x.shape))
        return np.add(y, ax, out=y)

    def colsum(self, x):
        """``sum(x, 0)`` as one matrix-vector product (BLAS: 2x faster than
        ``x.sum(0)`` on a (200, 256) batch here)."""
        return np.matmul(_signs(self, x.shape[0], x.shape[0]), x)

    def signed_colsum(self, x, n_pos):
        """``sum(x[:n_pos], 0) - sum(x[n_pos:], 0)`` as one matrix-vector product (one
        pass, not two sums and a difference: 2x faster on a (200, 768) batch)."""
        return np.matmul(_signs(self, x.shape[0], n_pos), x)

    def all_finite(self, *arrays):
        return all(bool(np.isfinite(a).all()) for a in arrays)


class TorchBackend:
    """Operations on torch tensors on ``device`` ("cpu", "cuda", "cuda:1", ...)."""

    name = "torch"

    def __init__(self, dtype, device="cpu", precision="float32"):
        import torch

        self.torch = torch
        self.dtype = torch.float32 if np.dtype(dtype) == np.float32 else torch.float64
        self.np_dtype = np.dtype(dtype)
        self.device = torch.device(device)
        if self.device.type == "cuda" and not torch.cuda.is_available():
            raise InputError(f"device={device!r} was asked for, but torch finds no CUDA "
                             "device on this machine.")
        # "bfloat16": the products read bfloat16 copies of their operands (W's kept
        # between its updates, see track_weights) and their results are rounded to
        # bfloat16 before they join the float32 (or float64) working arrays; every
        # other operation, the weights, their velocity and the biases stay in ``dtype``
        if precision not in ("float32", "bfloat16"):
            raise InputError(f"Unknown training precision {precision!r}; expected "
                             "'float32' or 'bfloat16'.")
        self.low = torch.bfloat16 if precision == "bfloat16" else None
        self._W = self._W_low = None
        if self.low is not None:
            warn_if_emulated_bfloat16(torch, self.device)

    def asarray(self, x):
        """``x`` on the device; shares memory with a NumPy array on the CPU."""
        return self.torch.as_tensor(np.ascontiguousarray(x, dtype=self.np_dtype),
                                    device=self.device)

    def copy(self, x):
        return self.torch.tensor(np.asarray(x, dtype=self.np_dtype), device=self.device)

    def to_numpy(self, x):
        return x.detach().to("cpu").numpy()

    def copy_weights(self, x):
        """As :meth:`copy` (torch keeps W in C order: not measured otherwise in a fit)."""
        return self.copy(x)

    def empty(self, shape):
        return self.torch.empty(shape, dtype=self.dtype, device=self.device)

    def generator(self, seed):
        if self.device.type == "cpu":
            # On the CPU, NumPy's SFC64 fills the tensor's memory in place: 2-3x faster
            # than torch's CPU generator for these sizes (measured).
            return np.random.Generator(np.random.SFC64(int(seed)))
        g = self.torch.Generator(device=self.device)
        g.manual_seed(int(seed))
        return g

    def uniform_(self, gen, out):
        if isinstance(gen, np.random.Generator):
            gen.random(out=out.numpy(), dtype=self.np_dtype)
            return out
        return out.uniform_(generator=gen)

    def normal_(self, gen, out):
        if isinstance(gen, np.random.Generator):
            gen.standard_normal(out=out.numpy(), dtype=self.np_dtype)
            return out
        return out.normal_(generator=gen)

    def index_array(self, idx):
        return self.torch.as_tensor(idx, device=self.device)

    def take_rows(self, X, idx, out):
        return self.torch.index_select(X, 0, idx, out=out)

    def sigmoid_(self, x):
        return x.sigmoid_()

    def bernoulli_(self, gen, p, out, scratch):
        self.uniform_(gen, scratch)
        # ceil(p - U) is 1 where U < p and 0 (or -0) elsewhere, for p, U in [0, 1]:
        # two in-place ops, no boolean temporary
        return self.torch.sub(p, scratch, out=out).ceil_()

    def track_weights(self, W):
        """Tell the backend which array is the weight matrix being trained: in bfloat16
        precision the products then read one bfloat16 copy of it, made once a batch by
        :meth:`momentum_step_` (its one writer), instead of a conversion per product."""
        if self.low is not None:
            self._W, self._W_low = W, W.to(self.low)

    def _lowp(self, x):
        """``x`` in bfloat16 for a product: W's kept copy (or its transpose) when ``x``
        is W or ``W.T``, else a conversion."""
        W = self._W
        if W is not None and x.data_ptr() == W.data_ptr():
            if x.shape == W.shape and x.stride() == W.stride():
                return self._W_low
            if x.shape == W.shape[::-1] and x.stride() == W.stride()[::-1]:
                return self._W_low.T
        return x.to(self.low)

    def matmul(self, a, b, out):
        if self.low is not None:
            return out.copy_(self.torch.mm(self._lowp(a), self._lowp(b)))
        return self.torch.matmul(a, b, out=out)

    def affine(self, x, w, bias, out):
        """``out <- x @ w + bias`` in one addmm (bfloat16: the product, then the bias
        added in ``dtype``)."""
        if self.low is not None:
            return self.torch.add(self.torch.mm(self._lowp(x), self._lowp(w)), bias,
                                  out=out)
        return self.torch.addmm(bias, x, w, out=out)

    def momentum_step_(self, W, dW, H, V, alpha, mu, decay, l1=0.0):
        """As :meth:`NumpyBackend.momentum_step_`: the product and the momentum in one
        addmm_ (the scaling is the GEMM's own alpha and beta), then two passes. In
        bfloat16 precision the product is a bfloat16 GEMM, added to ``dW`` in
        ``dtype``, and W's bfloat16 copy is refreshed after the update."""
        if self.low is not None:
            grad = self.torch.mm(self._lowp(H).T, self._lowp(V))
            if mu != 1:
                dW.mul_(mu)
            dW.add_(grad, alpha=alpha)
        else:
            dW.addmm_(H.T, V, beta=mu, alpha=alpha)
        if decay:
            dW.add_(W, alpha=-decay)
        if l1:
            dW.add_(self.torch.sign(W), alpha=-l1)
        W.add_(dW)
        if self.low is not None and W is self._W:
            self._W_low.copy_(W)
        return W

    def axpy_(self, y, x, a):
        return y.add_(x, alpha=a)

    def colsum(self, x):
        """``sum(x, 0)`` as one matrix-vector product."""
        return self.torch.mv(x.T, _signs(self, x.shape[0], x.shape[0]))

    def signed_colsum(self, x, n_pos):
        """``sum(x[:n_pos], 0) - sum(x[n_pos:], 0)`` as one matrix-vector product."""
        return self.torch.mv(x.T, _signs(self, x.shape[0], n_pos))

    def all_finite(self, *arrays):
        return all(bool(self.torch.isfinite(a).all()) for a in arrays)


def _signs(be, n, n_pos):
    """The backend's vector of ``n`` signs, +1 for the first ``n_pos``, -1 after: kept
    per ``(n, n_pos)`` on the backend, so a batch allocates nothing."""
    cache = be.__dict__.setdefault("_signs", {})
    signs = cache.get((n, n_pos))
    if signs is None:
        signs = np.ones(n, dtype=be.dtype if be.name == "numpy" else be.np_dtype)
        signs[n_pos:] = -1
        signs = cache[(n, n_pos)] = be.copy(signs)
    return signs


def _callers_level():
    """The ``stacklevel`` that names, to the function calling this one, the first frame
    outside tinyplaces, scikit-learn and joblib (a ``fit`` wrapper, a Pipeline's
    ``Memory`` call sit between): the user's line, however deep the backend was made
    (in a worker thread, the thread's own first frame)."""
    import sys

    package = os.path.dirname(os.path.dirname(__file__)) + os.sep
    libraries = tuple(f"{os.sep}{name}{os.sep}" for name in ("sklearn", "joblib"))
    frame, level = sys._getframe(1), 1
    while frame is not None and (frame.f_code.co_filename.startswith(package) or any(
            lib in frame.f_code.co_filename for lib in libraries)):
        frame, level = frame.f_back, level + 1
    return level


def cpu_bfloat16_products(torch):
    """Whether this CPU multiplies bfloat16 in hardware (x86: AVX512-BF16 or AMX-BF16),
    from ``torch.cpu.get_capabilities()``; None where that does not tell (other
    architectures, a torch without it)."""
    get = getattr(getattr(torch, "cpu", None), "get_capabilities", None)
    if get is None:
        return None
    try:
        caps = get()
    except Exception:          # a torch build whose CPU probe fails: do not guess
        return None
    if caps.get("architecture") not in ("x86_64", "x86", "AMD64"):
        return None
    return bool(caps.get("avx512_bf16") or caps.get("amx_bf16"))


def warn_if_emulated_bfloat16(torch, device):
    """Warn once a process, naming the user's line, where ``training_precision=
    "bfloat16"`` trains on a CPU that :func:`cpu_bfloat16_products` says lacks bfloat16
    instructions: torch emulates them there, far slower than float32 (measured on an
    AVX2 CPU: a CD-1 epoch 16x, two epochs of the CNN 13x and more)."""
    if _warned["bfloat16"] or torch.device(device).type != "cpu":
        return
    if cpu_bfloat16_products(torch) is False:
        _warned["bfloat16"] = True      # once a process: a fit makes a backend per layer
        warnings.warn(
            "training_precision='bfloat16' on a CPU without bfloat16 instructions "
            "(AVX512-BF16 or AMX-BF16): torch emulates them, and training ran 13-16x "
            "slower than in float32 on an AVX2 CPU (benchmarks/bench_rbm.py); 'float32' is "
            "faster here.", UserWarning, stacklevel=_callers_level())


def require_torch():
    """``import torch``, or a one-line InputError naming the extra to install."""
    try:
        import torch  # noqa: F401
    except ImportError as exc:
        raise InputError("backend='torch' needs PyTorch: pip install 'tinyplaces[torch]'"
                         ) from exc


def get_backend(name, dtype, device="cpu", precision="float32"):
    """Return the backend called ``name`` ("numpy" or "torch") for arrays of ``dtype``;
    ``precision`` "bfloat16" (torch only, checked by TorchBackend) for bfloat16 products."""
    if name == "numpy":
        if device not in (None, "cpu"):
            raise InputError(f"The numpy backend runs on the CPU only; got device={device!r}."
                             " Use backend='torch' for a GPU.")
        if precision != "float32":
            raise InputError(f"training_precision={precision!r} needs backend='torch' "
                             "(NumPy has only float32 products); got backend='numpy'.")
        return NumpyBackend(dtype)
    if name == "torch":
        require_torch()
        return TorchBackend(dtype, device or "cpu", precision)
    raise InputError(f"Unknown backend {name!r}; expected 'numpy' or 'torch'.")
