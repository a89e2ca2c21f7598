"""The private cache of compiled libraries (the closed loop's stepper, :mod:`nmpnn_design.closed_loop.stepper`).

Location
--------
``NMPNN_DESIGN_CACHE``, else ``$XDG_CACHE_HOME/nmpnn-design``, else ``~/.cache/nmpnn-design``; one
sub-folder per CasADi version (:func:`cache_dir`).

The trust rule
--------------
A library from the cache runs its code in this process, also inside ``nmpnn-design verify``, so
nothing in it is trusted by name:

1. **A private folder.**  The root and its per-version sub-folder must each be a real directory
   (not a symbolic link) owned by this user and writable by no one else; a missing one is created
   with mode 0700, and one of ours is set to 0700.  Any other folder (another owner, group or world
   writable, a link, a file, not writable) is not used: the process takes a fresh private folder of
   its own (``tempfile.mkdtemp``, mode 0700, removed at exit) and says so once.  There is no
   fallback into a shared folder.
2. **An entry is a library and its manifest**, ``NAME.so`` and ``NAME.json`` =
   ``{"format", "key", "library_sha256", "source_sha256", "size"}``, each written under a temporary
   name and renamed into place, the manifest last.
3. **An entry is used only when it checks out**: both files are regular files (not links, FIFOs or
   devices) owned by this user, writable by no one else and of bounded size, read without blocking;
   the manifest names the expected key and the SHA-256 of the C source *this process generated*; the
   library's bytes have the manifest's SHA-256.  Anything else — truncated, foreign, linked, a FIFO,
   another closed loop's library under this name, a manifest that does not parse or does not match —
   is ignored with one warning: the caller compiles the library anew (the new entry replaces the
   bad one) or, without a compiler, falls back to CVODES.  Never a crash, a hang, or a library of
   unknown origin.
4. **What is loaded is a private copy** of the bytes that checked out (:func:`loadable`), in this
   process's own folder: a cache file changed after the check (even truncated in place, which would
   kill a process that has it mapped with SIGBUS) cannot change or crash the code that runs.

The check is against corruption and against other users; it cannot be against this user, who may
write the folder anyway (a manifest does not prove which source a library was compiled from).
"""

from __future__ import annotations

import atexit
import contextlib
import hashlib
import json
import os
import shutil
import stat
import tempfile
import threading
import warnings
from pathlib import Path
from typing import Optional

__all__ = ["MANIFEST_FORMAT", "MAX_LIBRARY_BYTES", "cache_dir", "library_dir", "loadable", "lookup", "sha256",
           "store"]

#: Format name of a manifest.
MANIFEST_FORMAT = "nmpnn-design-library-v1"
#: Largest library read from the cache (larger files are ignored): far above any closed loop's stepper.
MAX_LIBRARY_BYTES = 1 << 30
#: Largest manifest read.
_MAX_MANIFEST_BYTES = 1 << 16

_LOCK = threading.Lock()
_SAID: set = set()
_PRIVATE: dict = {}          # {"dir": Path} of this process's own folder, once made


def sha256(data: bytes) -> str:
    """Hex SHA-256 of ``data``."""
    return hashlib.sha256(data).hexdigest()


def cache_dir() -> Path:
    """The configured cache folder (``NMPNN_DESIGN_CACHE`` / XDG cache / ``~/.cache``), per CasADi version;
    whether it is used is :func:`library_dir`'s decision."""
    import casadi as ca

    root = os.environ.get("NMPNN_DESIGN_CACHE")
    if not root:
        root = os.path.join(os.environ.get("XDG_CACHE_HOME") or os.path.join(Path.home(), ".cache"),
                            "nmpnn-design")
    return Path(root) / f"casadi-{ca.__version__}"


def _say_once(message: str):
    if message not in _SAID:
        _SAID.add(message)
        warnings.warn(message, RuntimeWarning, stacklevel=3)


def _private_problem(path: Path, create: bool) -> Optional[str]:
    """Why ``path`` is not a private folder of this user (None when it is, after creating it with mode 0700
    when missing and ``create``, or setting one of ours to 0700)."""
    try:
        info = os.lstat(path)
    except FileNotFoundError:
        if not create:
            return "it does not exist"
        try:
            os.mkdir(path, 0o700)
        except FileExistsError:
            pass
        except OSError as exc:
            return f"it cannot be created ({exc.strerror or exc})"
        info = os.lstat(path)
    except OSError as exc:
        return f"it cannot be read ({exc.strerror or exc})"
    if stat.S_ISLNK(info.st_mode):
        return "it is a symbolic link"
    if not stat.S_ISDIR(info.st_mode):
        return "it is not a directory"
    if info.st_uid != os.getuid():
        return f"it belongs to another user (uid {info.st_uid})"
    if info.st_mode & 0o022:
        return f"others may write it (mode {stat.S_IMODE(info.st_mode):o})"
    if stat.S_IMODE(info.st_mode) != 0o700:
        try:
            os.chmod(path, 0o700)
        except OSError as exc:
            return f"its mode cannot be set to 0700 ({exc.strerror or exc})"
    if not os.access(path, os.W_OK | os.X_OK):
        return "it cannot be written"
    return None


def _own_folder() -> Path:
    """This process's fresh private folder (made once, removed at exit)."""
    with _LOCK:
        if "dir" not in _PRIVATE:
            folder = Path(tempfile.mkdtemp(prefix="nmpnn-design-cache-"))
            atexit.register(shutil.rmtree, folder, True)
            _PRIVATE["dir"] = folder
        return _PRIVATE["dir"]


def library_dir() -> Path:
    """The folder libraries are read from and written to: the configured cache when it is private
    (module docstring, rule 1), else this process's own private folder (said once)."""
    configured = cache_dir()
    for folder in (configured.parent, configured):
        problem = _private_problem(folder, create=True)
        if problem is not None:
            own = _own_folder()
            _say_once(f"the stepper cache {folder} is not used: {problem}; this process uses its own private "
                      f"folder {own}")
            return own
    return configured


def _read_private_file(path: Path, limit: int) -> bytes:
    """The bytes of ``path`` if it is a regular file of this user that no one else may write, at most
    ``limit`` bytes; else :class:`ValueError` with the reason.  Opened without following links and without
    blocking (a FIFO cannot hang the process)."""
    flags = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        before = os.lstat(path)
    except FileNotFoundError:
        raise ValueError("missing") from None
    if stat.S_ISLNK(before.st_mode):
        raise ValueError("a symbolic link")
    if not stat.S_ISREG(before.st_mode):
        raise ValueError("not a regular file")
    try:
        fd = os.open(path, flags)
    except OSError as exc:
        raise ValueError(f"cannot be opened ({exc.strerror or exc})") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise ValueError("not a regular file")
        if info.st_uid != os.getuid():
            raise ValueError(f"owned by another user (uid {info.st_uid})")
        if info.st_mode & 0o022:
            raise ValueError(f"writable by others (mode {stat.S_IMODE(info.st_mode):o})")
        if info.st_size > limit:
            raise ValueError(f"too large ({info.st_size} bytes)")
        chunks, total = [], 0
        while True:
            chunk = os.read(fd, 1 << 20)
            if not chunk:
                break
            total += len(chunk)
            if total > limit:
                raise ValueError(f"too large (more than {limit} bytes)")
            chunks.append(chunk)
        return b"".join(chunks)
    finally:
        os.close(fd)


def _check_entry(folder: Path, name: str, key: str, source_sha256: str) -> bytes:
    """The library bytes of a valid entry (module docstring, rule 3); :class:`ValueError` with the reason."""
    library, manifest = folder / f"{name}.so", folder / f"{name}.json"
    try:
        raw = _read_private_file(manifest, _MAX_MANIFEST_BYTES)
    except ValueError as exc:
        raise ValueError(f"manifest {manifest.name} {exc}") from None
    try:
        meta = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        raise ValueError(f"manifest {manifest.name} does not parse") from None
    if not isinstance(meta, dict) or meta.get("format") != MANIFEST_FORMAT:
        raise ValueError(f"manifest {manifest.name} is not a {MANIFEST_FORMAT} manifest")
    if meta.get("key") != key or meta.get("source_sha256") != source_sha256:
        raise ValueError(f"manifest {manifest.name} is of another C source (not the one generated now)")
    try:
        blob = _read_private_file(library, MAX_LIBRARY_BYTES)
    except ValueError as exc:
        raise ValueError(f"library {library.name} {exc}") from None
    if len(blob) != meta.get("size") or sha256(blob) != meta.get("library_sha256"):
        raise ValueError(f"library {library.name} does not have the manifest's SHA-256 (truncated or replaced)")
    return blob


def lookup(name: str, key: str, source_sha256: str) -> Optional[bytes]:
    """The library bytes of the valid entry ``name`` of the C source with SHA-256 ``source_sha256`` (and
    ``key``), from :func:`library_dir`; None when there is none.  An entry that is present but does not check
    out is ignored with one warning naming the reason."""
    folder = library_dir()
    if not any(os.path.lexists(folder / f"{name}{suffix}") for suffix in (".so", ".json")):
        return None                                   # no entry at all: nothing to say
    try:
        return _check_entry(folder, name, key, source_sha256)
    except ValueError as exc:
        _say_once(f"ignored the cached library {folder / name}: {exc}; it is built anew")
    return None


def loadable(name: str, blob: bytes) -> Path:
    """A private copy of the library ``blob`` in this process's own folder, to be loaded (rule 4)."""
    path = _own_folder() / f"{name}.{sha256(blob)[:16]}.so"
    if not path.exists():
        _write_atomic(path, blob)
    return path


def _write_atomic(path: Path, blob: bytes):
    """``blob`` to ``path`` by a temporary file of the same folder (mode 0600) renamed into place."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.stem + ".", suffix=".part")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(blob)
        os.chmod(tmp, 0o600)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _write_entry(folder: Path, name: str, blob: bytes, manifest: bytes) -> Path:
    _write_atomic(folder / f"{name}.so", blob)
    _write_atomic(folder / f"{name}.json", manifest)      # the manifest last: a reader sees both or neither
    return folder / f"{name}.so"


def store(name: str, blob: bytes, key: str, source_sha256: str) -> Optional[Path]:
    """Write the library ``blob`` and its manifest as entry ``name`` of the cache (rule 2), for later processes;
    the library's cache path, or None when the cache cannot be written (said once: this process then keeps its
    libraries in its own folder only)."""
    manifest = json.dumps({"format": MANIFEST_FORMAT, "key": key, "library_sha256": sha256(blob),
                           "source_sha256": source_sha256, "size": len(blob)}, sort_keys=True).encode()
    folder = library_dir()
    try:
        return _write_entry(folder, name, blob, manifest)
    except OSError as exc:
        _say_once(f"the stepper cache {folder} cannot be written ({exc.strerror or exc}); this process keeps its "
                  f"libraries in its own private folder {_own_folder()}")
        return None
