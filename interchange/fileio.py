"""Safe file output and the files an input reads.

- :func:`atomic_path` / :func:`atomic_open`: write to a temporary file beside the target,
  then rename; the temporary file is removed on any failure, and on SIGTERM too once
  :func:`cleanup_on_sigterm` is installed (the command line does).
- :func:`input_files`: every file an input reads: the file itself, and for USD every
  layer, sublayer, reference, payload, value clip and asset it composes or names, for
  glTF its buffer and image files. :func:`check_not_input` refuses an output that is any
  of them (writing over a sublayer of the input would destroy the skeleton it composes).
- The sandbox (``--sandbox`` or ``USDINBETWEEN_SANDBOX=1``): :func:`check_usd_layers`
  refuses a USD input whose composition arcs or assets leave the input file's folder,
  before any such layer is opened (glTF buffers and images are always held to the
  file's folder by the glTF reader).
"""
from __future__ import annotations

import contextlib
import json
import os
import signal
import stat
import struct
import tempfile
import threading
from pathlib import Path

from .errors import InputError
from .usdcrate import check_crate_file

SANDBOX_ENV = "USDINBETWEEN_SANDBOX"
_sandbox_flag = False
_USD_EXT = (".usd", ".usda", ".usdc", ".usdz")
_GLTF_EXT = (".gltf", ".glb", ".vrma")


def _check_not_read_only(path: Path) -> None:
    """Refuse to replace an existing file nobody may write (a version-controlled file not
    checked out, a file locked by hand): the rename would replace it, even as root."""
    try:
        mode = path.stat().st_mode
    except OSError:
        return
    if stat.S_ISREG(mode) and not mode & (stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH):
        raise InputError(f"{path}: the output exists and is read-only (checked in to version control?); make it "
                         "writable or choose another output")


@contextlib.contextmanager
def atomic_path(path, suffix: str | None = None):
    """Yield a temporary path in the target's folder; rename it onto ``path`` only if
    the block succeeds, so a failure (disk full, bad data, SIGTERM) leaves any previous
    file intact and no temporary file behind."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise InputError(f"{path}: output folder {folder} does not exist")
    _check_not_read_only(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=suffix if suffix is not None else path.suffix,
                                   dir=folder)
    except OSError as e:    # named as the user gave it, not as the hidden temporary file (found by QA)
        raise InputError(f"{path}: cannot write in folder {folder} ({e.strerror or e})") from None
    os.close(fd)
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; outputs get the usual permissions
        yield Path(tmp)
        try:
            os.replace(tmp, path)
        except OSError as e:
            raise InputError(f"{path}: cannot be written ({e.strerror or e})") from None
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_open(path, mode: str = "w", **kw):
    with atomic_path(path) as tmp:
        with open(tmp, mode, **kw) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())


class Terminated(SystemExit):
    """Raised in the main thread by SIGTERM once :func:`cleanup_on_sigterm` is installed,
    so ``finally`` blocks (temporary files) run; exit status 143 as for SIGTERM."""

    def __init__(self):
        super().__init__(128 + signal.SIGTERM)


def _on_sigterm(signum, frame):
    raise Terminated()


def cleanup_on_sigterm() -> None:
    """Turn SIGTERM into :class:`Terminated` (a SystemExit) in this process, so an atomic
    write in progress removes its temporary file. Only from the main thread; a handler
    somebody else installed is left alone."""
    if threading.current_thread() is not threading.main_thread():
        return
    if signal.getsignal(signal.SIGTERM) in (signal.SIG_DFL, None, _on_sigterm):
        signal.signal(signal.SIGTERM, _on_sigterm)


# --------------------------------------------------------------------- sandbox

def set_sandbox(on: bool = True) -> None:
    global _sandbox_flag
    _sandbox_flag = bool(on)


def sandbox_enabled() -> bool:
    return _sandbox_flag or os.environ.get(SANDBOX_ENV, "").strip().lower() in ("1", "true", "yes", "on")


def _inside(p: Path, folder: Path) -> bool:
    return p == folder or folder in p.parents


def _package_file(resolved: str) -> str:
    """'/a/b.usdz[x/y.usdc]' -> '/a/b.usdz' (a layer inside a package is the package)."""
    return resolved.split("[", 1)[0] if resolved.endswith("]") and "[" in resolved else resolved


def _usd_walk(path: str, folder: Path | None):
    """The layer files a USD input composes (itself, sublayers, references, payloads,
    recursively), without composing a stage. ``folder``: refuse (InputError) any arc that
    resolves outside it, before opening it."""
    from pxr import Sdf, Tf
    top = str(Path(path).resolve())
    todo, seen, files = [top], set(), []
    while todo:
        p = todo.pop()
        if p in seen:
            continue
        seen.add(p)
        files.append(Path(_package_file(p)))
        check_crate_file(_package_file(p))        # before USD sizes buffers from the file's counts
        try:
            layer = Sdf.Layer.FindOrOpen(p)
        except Tf.ErrorException:
            layer = None
        if layer is None:
            continue
        deps = list(layer.GetCompositionAssetDependencies())
        with contextlib.suppress(Exception):  # value clips and other asset-valued metadata
            deps += [str(d) for d in layer.GetExternalAssetDependencies()]
        for dep in deps:
            dep = str(dep)
            if not dep:
                continue
            absolute = str(layer.ComputeAbsolutePath(dep))
            if "\0" in absolute:      # no file can have this path; in sandbox mode say so, else let USD report it
                if folder is not None:
                    raise InputError(f"{path}: layer {layer.identifier} composes an asset path with a NUL byte "
                                     f"(@{dep[:120]!r}@); refused")
                continue
            target = Path(_package_file(str(absolute)))
            if folder is not None:
                if "://" in str(absolute) or not target.is_absolute() or not _inside(target.resolve(), folder):
                    raise InputError(f"{path}: layer {layer.identifier} composes @{dep[:120]}@, outside the input's "
                                     f"folder {folder}; refused in sandbox mode ({SANDBOX_ENV}=1 / --sandbox)")
            todo.append(str(absolute))
    return files


def check_usd_layers(path) -> None:
    """Every layer a USD input composes checked (:mod:`.usdcrate`) before USD opens it
    (InputError for a damaged binary layer), in one walk; in sandbox mode also refuse a
    composition arc or asset outside the input's folder."""
    if not sandbox_enabled():
        _usd_walk(str(path), None)
        return
    folder = Path(path).resolve().parent
    _usd_walk(str(path), folder)
    from pxr import Tf, UsdUtils
    try:
        _layers, assets, unresolved = UsdUtils.ComputeAllDependencies(str(path))
    except Tf.ErrorException:
        return  # the reader reports the broken file
    for a in list(assets) + list(unresolved):
        a = _package_file(str(a))
        t = Path(a) if os.path.isabs(a) else Path(path).resolve().parent / a
        if "\0" in a or "://" in a or not _inside(t.resolve(), folder):
            raise InputError(f"{path}: the stage names asset @{a[:120]}@, outside the input's folder {folder}; "
                             f"refused in sandbox mode ({SANDBOX_ENV}=1 / --sandbox)")


# --------------------------------------------------------------------- inputs

def _gltf_uris(p: Path) -> list[Path]:
    raw = p.read_bytes()
    if raw[:4] == b"glTF" and len(raw) >= 20:
        n, kind = struct.unpack_from("<II", raw, 12)
        raw = raw[20:20 + n] if kind == 0x4E4F534A else b"{}"
    doc = json.loads(raw.decode("utf-8-sig"))
    out = []
    for key in ("buffers", "images"):
        items = doc.get(key) if isinstance(doc, dict) else None
        for it in items if isinstance(items, list) else []:
            uri = it.get("uri") if isinstance(it, dict) else None
            if isinstance(uri, str) and uri and not uri.startswith("data:") and "\0" not in uri:
                import urllib.parse
                out.append(p.parent / urllib.parse.unquote(uri))
    return out


_deps_cache: dict = {}


def input_files(path) -> list[Path]:
    """Every file ``path`` reads, as far as it can be told (a broken input gives what
    could be found; its reader reports the problem)."""
    p = Path(path)
    files = [p]
    try:
        st = p.stat()
    except OSError:
        return files
    key = (str(p.resolve()), st.st_mtime_ns, st.st_size)
    if key in _deps_cache:
        return _deps_cache[key]
    ext = p.suffix.lower()
    try:
        if ext in _USD_EXT:
            files += _usd_walk(str(p), None)
            from pxr import UsdUtils
            layers, assets, _unresolved = UsdUtils.ComputeAllDependencies(str(p))
            files += [Path(_package_file(str(x.realPath or x.identifier))) for x in layers]
            files += [Path(_package_file(str(a))) for a in assets]
        elif ext in _GLTF_EXT:
            files += _gltf_uris(p)
    except Exception:  # noqa: BLE001 - unreadable input: its reader says why
        pass
    uniq, seen = [], set()
    for f in files:
        if f is not p and "\0" in str(f):
            continue  # not a path any file can have (a NUL byte in an asset path)
        try:
            k = str(f.resolve()) if f is not p else None
        except (OSError, ValueError, RuntimeError):
            continue
        if k not in seen:
            seen.add(k)
            uniq.append(f)
    _deps_cache[key] = uniq
    return uniq


def _same(a: Path, b: Path) -> bool:
    try:
        if a.resolve() == b.resolve():
            return True
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except (OSError, ValueError, RuntimeError):
        return False


def check_not_input(out, *inputs) -> None:
    """Refuse an output path that names one of the inputs, or any file an input reads
    (a USD layer, sublayer, reference, payload or asset; a glTF buffer or image), and an
    existing read-only output (refused before the work, not at the rename)."""
    out = Path(out)
    _check_not_read_only(out)
    for i in inputs:
        if i is None:
            continue
        i = Path(i)
        if _same(out, i):
            raise InputError(f"{out}: output path is the input file; choose another (inputs are never overwritten)")
        for f in input_files(i)[1:]:
            if _same(out, f):
                raise InputError(f"{out}: output path is a file the input {i} reads ({f.name}); choose another "
                                 f"(inputs are never overwritten)")


@contextlib.contextmanager
def quiet_stderr():
    """Send what libraries print on file descriptor 2 during the block (USD's C++
    diagnostics from any thread, Boost.Python's messages) to a discarded temporary file,
    so the command line's own one-line message is all that reaches the user. Python's
    ``sys.stderr`` keeps the terminal when it is one (progress bars); otherwise it is
    captured too."""
    import sys
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError, AttributeError):
        yield
        return
    tty = False
    with contextlib.suppress(Exception):
        tty = sys.stderr.isatty()
    old_py, py = sys.stderr, None
    sink = tempfile.TemporaryFile()
    try:
        os.dup2(sink.fileno(), 2)
        py = os.fdopen(os.dup(saved if tty else sink.fileno()), "w", buffering=1, errors="replace")
        sys.stderr = py
        yield
    finally:
        sys.stderr = old_py
        if py is not None:
            with contextlib.suppress(Exception):
                py.close()
        os.dup2(saved, 2)
        os.close(saved)
        sink.close()
