"""Files, checked: the one place a command makes the folder it writes into and holds it, writes a file
whole (never through a link, a FIFO or a device), and reads a small file people write (bounded, UTF-8,
TOML bounded in its nesting before it is parsed).

Every problem is an :class:`~ikbench.errors.InputError` naming the path and what is
wrong (an empty name, a file where a folder should be, a path under a file, a folder
that cannot be created or written, a link), raised before any work starts.
"""

from __future__ import annotations

import os
import stat
import tomllib
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path

from ikbench.errors import InputError


def prepare_out_dir(path: str | Path, option: str = "--out") -> Path:
    """``path`` as an existing, writable folder (made if missing); InputError otherwise."""
    if str(path).strip() == "":
        raise InputError(f"{option} must name a folder, got an empty name")
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise InputError(f"{option} {out} is a file, not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise InputError(f"{option} {out}: a part of the path is a file, not a folder") from None
    except OSError as exc:
        raise InputError(f"{option} {out}: cannot create the folder ({exc.strerror or exc})") from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise InputError(f"{option} {out}: the folder is not writable")
    return out


LOCK_NAME = ".ikbench.lock"


@contextmanager
def exclusive(folder: Path, what: str) -> Iterator[None]:
    """Hold ``folder`` for one writer (``what`` it is, for the message) while the block runs: a second
    writer is refused at once with an InputError (an advisory lock on ``folder/.ikbench.lock``, freed
    by the system if the holder dies)."""
    import fcntl

    path = folder / LOCK_NAME
    try:  # never through a link, never blocked by a FIFO planted there
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC, 0o666)
    except OSError as exc:
        raise InputError(f"cannot lock {folder} for {what} ({_why(exc, path)})") from None
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise InputError(f"cannot lock {folder} for {what}: {path} is not a regular file (nothing was touched)")
    handle = os.fdopen(fd, "r+")
    with handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.seek(0)
            holder = handle.read().strip() or "another process"
            raise InputError(
                f"{folder} is in use by {holder}; wait for it to finish or choose another --out (nothing was touched)"
            ) from None
        handle.seek(0)
        handle.truncate()
        handle.write(f"{what} (process {os.getpid()})")
        handle.flush()
        try:
            yield
        finally:
            handle.seek(0)
            handle.truncate()
            fcntl.flock(handle, fcntl.LOCK_UN)


def _why(exc: OSError, path: Path) -> str:
    """What an open refused, in words (a link refused by O_NOFOLLOW is ELOOP)."""
    import errno

    if exc.errno == errno.ELOOP:
        return f"{path} is a symbolic link; ikbench reads and writes files in its folders, never through a link"
    return exc.strerror or str(exc)


def inside(root: Path, path: Path, option: str = "--out") -> Path:
    """``path`` (below ``root``) when no part of it below ``root`` is a symbolic link, so that what a command
    writes or deletes there stays inside ``root``; InputError naming the link otherwise."""
    part = root
    for name in path.relative_to(root).parts:
        part = part / name
        if part.is_symlink():
            raise InputError(
                f"{part} is a symbolic link; {option} {root}: ikbench writes and deletes only inside the folder, "
                "never through a link (nothing was touched)"
            )
    return path


def writable_file(path: Path) -> Path:
    """``path`` when it is missing or a regular file (a command may replace it): InputError for a link, a
    FIFO, a device or a folder there, which a write would follow, block on or destroy."""
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return path
    if not stat.S_ISREG(mode):
        kind = "a symbolic link" if stat.S_ISLNK(mode) else "a folder" if stat.S_ISDIR(mode) else "not a regular file"
        raise InputError(
            f"{path} is {kind}; ikbench writes only regular files, never through one (nothing was touched)"
        )
    return path


def read_regular(path: Path, what: str, max_bytes: int) -> bytes:
    """The bytes of ``path`` when it is a regular file (not a link, a FIFO or a device) of at most
    ``max_bytes``; InputError naming it otherwise. Never blocks, never reads without bound."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as exc:
        raise InputError(f"{what} {path} cannot be read ({_why(exc, path)})") from None
    with os.fdopen(fd, "rb") as f:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise InputError(f"{what} {path} is not a regular file")
        data = f.read(max_bytes + 1)
    if len(data) > max_bytes:
        raise InputError(f"{what} {path} is larger than {max_bytes // 1024} KiB")
    return data


MAX_TEXT_BYTES = 1 << 20  # a settings file or a grid: 1 MiB is thousands of lines


def existing_file(path: str | Path, what: str) -> Path:
    """``path`` if it is a regular file; InputError saying it is missing, a folder or a device (``what``
    it should be, for the message: "config file", "log file")."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{what} {path} is a folder, not a file")
    if not path.exists():
        raise InputError(f"{what} not found: {path}")
    if not path.is_file():
        raise InputError(f"{what} {path} is not a regular file")
    return path


def read_text(path: str | Path, what: str, max_bytes: int = MAX_TEXT_BYTES) -> str:
    """The UTF-8 text of a small file people write (``what`` it is, for the messages); InputError for a
    missing file, a folder, a device or a file larger than ``max_bytes``, or text that is not UTF-8."""
    path = existing_file(path, what)
    try:
        with path.open("rb") as f:
            data = f.read(max_bytes + 1)
    except OSError as exc:
        raise InputError(f"{what} {path} cannot be read ({exc.strerror or exc})") from None
    if len(data) > max_bytes:
        raise InputError(f"{what} {path} is larger than {max_bytes // 1024} KiB: not a file of settings")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"{what} {path} is not UTF-8 text (byte {exc.start})") from None


def current_umask() -> int:
    """The process's file-creation mask (read by setting it: there is no other way)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_atomic(path: str | Path, data: bytes | str) -> Path:
    """Write a small file whole or not at all: to a temporary file beside it, then renamed over it (a
    full disk or a crash leaves the previous file, or none, never half of one)."""
    import tempfile

    path = writable_file(Path(path))  # a link, a FIFO or a device there is refused, never replaced
    payload = data.encode() if isinstance(data, str) else data
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(handle, "wb") as f:
            f.write(payload)
        os.chmod(temporary, 0o666 & ~current_umask())  # mkstemp's 0600 would hide the file from everyone else
        os.replace(temporary, path)
    except BaseException:
        with suppress(OSError):
            os.unlink(temporary)
        raise
    return path


MAX_TOML_DEPTH = 16  # arrays and inline tables nested in a settings file or a grid
MAX_TOML_KEY_DOTS = 1000  # the dots of its dotted keys, all told (tomllib's cost grows with their square)
_BARE = frozenset("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789_-+:.")


def _toml_shape(text: str) -> tuple[int, int]:
    """The deepest nesting of arrays and inline tables, and the dots of dotted keys (a dot in a number or a
    date is none), in TOML ``text``: one pass outside strings and comments, so both are bounded before
    tomllib, whose recursion and whose dotted keys are not."""
    depth = deepest = dots = 0
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if c in "\"'":
            quote = text[i : i + 3] if text[i : i + 3] in ('"""', "'''") else c
            i += len(quote)
            while i < n and text[i : i + len(quote)] != quote:
                i += 2 if c == '"' and text[i] == "\\" else 1
            i += len(quote)
        elif c == "#":
            end = text.find("\n", i)
            i = n if end < 0 else end
        elif c in "[{":
            depth += 1
            deepest = max(deepest, depth)
            i += 1
        elif c in "]}":
            depth -= 1
            i += 1
        elif c in _BARE:
            j = i
            while j < n and text[j] in _BARE:
                j += 1
            token = text[i:j]
            count = token.count(".")
            at = token.find(".")
            number = count == 1 and 0 < at < len(token) - 1 and token[at - 1].isdigit() and token[at + 1].isdigit()
            dots += 0 if number else count
            i = j
        else:
            i += 1
    return deepest, dots


def parse_toml(text: str, where: str) -> dict:
    """TOML ``text`` as a dict; InputError naming ``where`` when it is not TOML or nests arrays, inline
    tables or dotted keys past :data:`MAX_TOML_DEPTH` / :data:`MAX_TOML_KEY_DOTS` (no settings file does)."""
    deepest, dots = _toml_shape(text)
    if deepest > MAX_TOML_DEPTH:
        raise InputError(f"{where}: arrays or inline tables nested {deepest} deep; at most {MAX_TOML_DEPTH}")
    if dots > MAX_TOML_KEY_DOTS:
        raise InputError(f"{where}: dotted keys with {dots} dots in all; at most {MAX_TOML_KEY_DOTS}")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{where} is not valid TOML: {exc}") from None
    except RecursionError:
        raise InputError(f"{where}: nested too deeply") from None
