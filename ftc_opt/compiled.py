"""Fast evaluation of CasADi functions: C code generation cached on disk, buffer-interface calls.

A plain ``casadi.Function`` call from Python costs tens of microseconds of overhead; the buffer
interface (``Function.buffer()``) writes straight into preallocated NumPy arrays for well under a
microsecond. :class:`FastFunction` wraps both: it compiles the function to a shared library when a
C compiler is available (keyed by a hash of the generated source, so the library is built once per
machine), falls back to CasADi's virtual machine otherwise, and exposes the outputs as NumPy
arrays in their natural (row-major) shape.

The cache (:func:`cache_dir`) is shared by concurrent processes and must survive crashes and
damaged files, because loading a truncated or altered shared library does not raise: it kills
the interpreter (bus error, segmentation fault). Hence:

* names come from the content: ``<function name>_<sha256 of source, flags and compiler>.so``;
* a library is built into a uniquely named temporary file inside the cache folder (same file
  system) and published with ``os.replace``, which is atomic and gives the published file a new
  inode, so a process that has the previous file mapped is not disturbed, and a reader sees
  either no file or a complete one; nothing in the cache is ever written in place;
* every library has a sidecar ``<library>.sha256`` holding its checksum, also published with
  ``os.replace`` (after the library); a library is loaded only after its bytes were checked
  against the sidecar, and a missing sidecar or a mismatch means "rebuild";
* the bytes checked are the bytes loaded: the library is first hard-linked (or, where links are
  not possible, copied) to a private name, the private file is hashed, loaded and unlinked, so
  a concurrent replacement of the cached file between the check and ``dlopen`` cannot slip in
  unverified bytes.

Concurrent builds of the same function are harmless: each process builds its own temporary
file and the last ``os.replace`` wins; every published pair is consistent because a process
only loads a library whose checksum it verified itself.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Literal

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from .errors import CompilationError, ShapeError

Mode = Literal["auto", "c", "vm"]

CHECKSUM_SUFFIX = ".sha256"
"""Suffix of a library's checksum sidecar (``<name>.so.sha256``: the hex sha256 digest)."""


def cache_dir() -> Path:
    """Folder of compiled libraries: ``$FTC_OPT_CACHE`` or ``~/.cache/ftc_opt``."""
    root = os.environ.get("FTC_OPT_CACHE")
    path = Path(root) if root else Path.home() / ".cache" / "ftc_opt"
    path.mkdir(parents=True, exist_ok=True)
    return path


def c_compiler() -> str | None:
    """Path of the C compiler used for code generation (``$CC``, cc, gcc or clang), if any."""
    for cand in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if cand and shutil.which(cand):
            return shutil.which(cand)
    return None


def generate_source(fun: ca.Function) -> str:
    """C source of ``fun`` (CasADi's code generator, kept in memory: no working-folder change)."""
    gen = ca.CodeGenerator(f"{fun.name()}.c", {"with_header": False, "casadi_real": "double"})
    gen.add(fun)
    return str(gen.dump())


def library_path(fun: ca.Function, flags: tuple[str, ...] = ("-O2",)) -> Path:
    """Cache path of ``fun``'s library: a function of its source, ``flags`` and the compiler."""
    cc = c_compiler()
    if cc is None:
        raise CompilationError("no C compiler found (set $CC)")
    return _library_path(fun.name(), generate_source(fun), flags, cc)


def _library_path(name: str, source: str, flags: tuple[str, ...], cc: str) -> Path:
    key = hashlib.sha256((source + " ".join(flags) + cc).encode()).hexdigest()[:16]
    return cache_dir() / f"{name}_{key}.so"


def _sha256_file(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _recorded_checksum(lib: Path) -> str | None:
    """The sidecar's digest, or None when it is missing or not a sha256 hex digest."""
    try:
        text = lib.with_name(lib.name + CHECKSUM_SUFFIX).read_text().strip()
    except (FileNotFoundError, UnicodeDecodeError):
        return None
    if len(text) != 64 or any(c not in "0123456789abcdef" for c in text):
        return None
    return text


def _publish(data_path: Path, final: Path) -> None:
    os.chmod(data_path, 0o755 if final.suffix == ".so" else 0o644)
    os.replace(data_path, final)


def _build(name: str, source: str, flags: tuple[str, ...], cc: str, out: Path) -> Path:
    """Build ``out`` and its sidecar atomically; return a private hard link to the new library.

    The private link (same inode as the published file unless another process has replaced it
    since) is what the caller loads: its checksum is the one just computed and written.
    """
    cache = out.parent
    with tempfile.TemporaryDirectory(dir=cache, prefix=f".build-{name}-") as tmp:
        c_file = Path(tmp) / f"{name}.c"  # a fixed name: it is recorded in the library
        c_file.write_text(source)
        so_tmp = Path(tmp) / f"{name}.so"
        cmd = [cc, *flags, "-fPIC", "-shared", str(c_file), "-o", str(so_tmp), "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp)
        if proc.returncode != 0 or not so_tmp.is_file():
            raise CompilationError(f"{' '.join(cmd)} failed:\n{proc.stderr[-2000:]}")
        digest = _sha256_file(so_tmp)
        private = _private_name(out)
        _link_or_copy(so_tmp, private)
        sidecar = Path(tmp) / "checksum"
        sidecar.write_text(digest + "\n")
        _publish(so_tmp, out)  # the library first: a sidecar never precedes its library
        _publish(sidecar, out.with_name(out.name + CHECKSUM_SUFFIX))
    if _sha256_file(private) != digest:  # only a copy could differ (a failing disk)
        private.unlink(missing_ok=True)
        raise CompilationError(f"the library built for {out.name} does not match its checksum")
    return private


def _private_name(out: Path) -> Path:
    fd, name = tempfile.mkstemp(dir=out.parent, prefix=f".load-{os.getpid()}-", suffix=".so")
    os.close(fd)
    os.unlink(name)  # os.link needs a free name; mkstemp only reserved a unique one
    return Path(name)


def _link_or_copy(src: Path, dst: Path) -> None:
    """Hard-link ``src`` to ``dst`` (same inode, no copy), or copy where links are refused."""
    try:
        os.link(src, dst)
    except FileNotFoundError:
        raise
    except OSError:
        shutil.copyfile(src, dst)


def _verified_private_copy(lib: Path) -> Path | None:
    """A private name for the cached library whose bytes match its sidecar, else None.

    The cached file is linked (or copied) first and the private file is the one hashed, so the
    bytes verified are the bytes that will be loaded even if the cached file is replaced
    meanwhile.
    """
    expected = _recorded_checksum(lib)
    if expected is None or not lib.is_file():
        return None
    private = _private_name(lib)
    try:
        _link_or_copy(lib, private)  # FileNotFoundError: removed meanwhile
        if _sha256_file(private) == expected:
            return private
    except FileNotFoundError:
        pass
    private.unlink(missing_ok=True)
    return None


def compile_function(fun: ca.Function, flags: tuple[str, ...] = ("-O2",)) -> ca.Function:
    """Generate C for ``fun``, build it as a shared library (cached), and load it.

    A cached library is used only when its checksum matches its sidecar; otherwise (missing,
    truncated, altered, or without sidecar) it is rebuilt and replaced atomically. Raises
    :class:`CompilationError` if no compiler exists or the build fails.
    """
    cc = c_compiler()
    if cc is None:
        raise CompilationError("no C compiler found (set $CC)")
    name = fun.name()
    source = generate_source(fun)
    out = _library_path(name, source, flags, cc)
    private = _verified_private_copy(out) or _build(name, source, flags, cc, out)
    try:
        return ca.external(name, str(private))
    finally:
        # The loader keeps the mapping (and the inode) alive; the name is no longer needed.
        with contextlib.suppress(FileNotFoundError):
            private.unlink()


class FastFunction:
    """A CasADi function evaluated through the buffer interface into preallocated arrays.

    ``inputs`` are preallocated vectors (write into them, or pass arrays to :meth:`__call__`);
    ``outputs`` are NumPy arrays shaped as CasADi's outputs (row-major views of column-major
    buffers), overwritten at every call.
    """

    def __init__(self, fun: ca.Function, mode: Mode = "auto") -> None:
        self.name = fun.name()
        self.symbolic = fun
        self.compiled = False
        if mode in ("auto", "c"):
            try:
                fun = compile_function(fun)
                self.compiled = True
            except CompilationError:
                if mode == "c":
                    raise
        self.function = fun
        self._bind_buffers()

    def clone(self) -> FastFunction:
        """The same (already compiled or loaded) function with buffers of its own, so that two
        users can share different inputs or keep their outputs apart without building it twice."""
        other = object.__new__(FastFunction)
        other.name, other.symbolic = self.name, self.symbolic
        other.compiled, other.function = self.compiled, self.function
        other._bind_buffers()
        return other

    def _bind_buffers(self) -> None:
        fun = self.function
        self._buf, self._eval = fun.buffer()
        self.inputs: list[NDArray[np.float64]] = []
        for i in range(fun.n_in()):
            arr = np.zeros(fun.nnz_in(i))
            if fun.nnz_in(i) != fun.numel_in(i):
                raise ValueError(f"input {i} of {self.name} must be dense")
            self._buf.set_arg(i, memoryview(arr))  # type: ignore[call-arg,arg-type]
            self.inputs.append(arr)
        self.outputs: list[NDArray[np.float64]] = []
        self._raw_out = []
        for i in range(fun.n_out()):
            r, c = fun.size_out(i)
            raw = np.zeros((c, r))  # column-major buffer = transpose of the row-major view
            self._buf.set_res(i, memoryview(raw))  # type: ignore[call-arg,arg-type]
            self._raw_out.append(raw)
            self.outputs.append(raw.T if c > 1 else raw.reshape(r))
        self._dense_out = all(fun.nnz_out(i) == fun.numel_out(i) for i in range(fun.n_out()))
        if not self._dense_out:
            raise ValueError(f"outputs of {self.name} must be dense (wrap with ca.densify)")

    def share_input(self, i: int, array: NDArray[np.float64]) -> None:
        """Read input ``i`` from ``array`` itself from now on, not from a copy: a float64 vector
        of the input's size, or a Fortran-ordered matrix of its shape (CasADi's column-major
        order; e.g. an output of another FastFunction, which is one). Then ``inputs[i]`` is a
        flat view of ``array``, which this object keeps alive. Fill a shared input through its
        owner, and evaluate with :meth:`evaluate`: :meth:`__call__` copies its arguments into
        the inputs, and so would write into ``array``."""
        shape = self.function.size_in(i)
        if isinstance(array, np.ndarray) and array.dtype == np.float64:
            if array.ndim == 2 and array.shape == shape and array.flags.f_contiguous:
                flat = array.ravel(order="F")
            elif array.ndim == 1 and array.size == shape[0] * shape[1] and array.flags.contiguous:
                flat = array
            else:
                flat = None
            if flat is not None:
                self._buf.set_arg(i, memoryview(flat))  # type: ignore[call-arg,arg-type]
                self.inputs[i] = flat
                return
        got = (type(array).__name__, getattr(array, "dtype", None), getattr(array, "shape", None))
        raise ShapeError(
            f"input {i} of {self.name} can share a float64 vector of {shape[0] * shape[1]} or a "
            f"Fortran-ordered {shape[0]}x{shape[1]} float64 matrix, got {got}"
        )

    def __call__(self, *args: NDArray[np.float64]) -> list[NDArray[np.float64]]:
        """Copy ``args`` into the input buffers, evaluate, return the output arrays."""
        for dst, src in zip(self.inputs, args, strict=True):
            dst[:] = src
        self._eval()
        return self.outputs

    def evaluate(self) -> list[NDArray[np.float64]]:
        """Evaluate on the current contents of :attr:`inputs`."""
        self._eval()
        return self.outputs
