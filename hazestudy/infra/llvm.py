"""Locate a libLLVM that Dr.Jit's LLVM backend can use.

Dr.Jit 1.5 with libLLVM 15 (Debian 12's default) aborts every ``volpath`` render
("LLVM ERROR: Cannot select ... fminimum"); version 16 or newer works. Machines may
carry several versions, so we pick the newest suitable one, unless the user has set
``DRJIT_LIBLLVM_PATH`` themselves.
"""

from __future__ import annotations

import ctypes
import functools
import glob
import mmap
import os
import re
from dataclasses import dataclass

#: Oldest libLLVM major version known to work with Dr.Jit's LLVM backend here.
MIN_LLVM_MAJOR = 16

#: Environment variable Dr.Jit reads to find libLLVM.
ENV_VAR = "DRJIT_LIBLLVM_PATH"

#: Where Debian/Ubuntu packages put libLLVM (``libllvmNN``) and the llvm-NN trees.
SEARCH_GLOBS = (
    "/usr/lib/x86_64-linux-gnu/libLLVM*.so*",
    "/usr/lib/aarch64-linux-gnu/libLLVM*.so*",
    "/usr/lib/llvm-*/lib/libLLVM*.so*",
    "/usr/local/lib/libLLVM*.so*",
    "/opt/homebrew/opt/llvm/lib/libLLVM*.dylib",
    "/usr/local/opt/llvm/lib/libLLVM*.dylib",
)

#: What to tell a user who has none.
INSTALL_HINT = (
    "Dr.Jit's LLVM backend needs libLLVM >= {min} (libLLVM 15 aborts volpath renders). "
    "On Debian/Ubuntu run, as root: apt-get update && apt-get install -y libllvm19 "
    "(or `make setup`), or point {var} at a libLLVM.so of version >= {min}."
).format(min=MIN_LLVM_MAJOR, var=ENV_VAR)


class LLVMNotFoundError(RuntimeError):
    """No usable libLLVM was found; ``.candidates`` lists what was seen."""

    def __init__(self, message: str, candidates: list[tuple[str, int | None]]):
        super().__init__(message)
        self.candidates = candidates


@dataclass(frozen=True)
class LLVMChoice:
    path: str
    major: int | None
    source: str  # "environment" or "search"


#: The version string every libLLVM embeds (``llvm::cl`` prints it for ``--version``).
_VERSION_MARK = b"LLVM version "
#: Magic numbers of shared libraries: ELF, Mach-O (32/64-bit, both byte orders, fat).
_LIBRARY_MAGIC = (b"\x7fELF", b"\xcf\xfa\xed\xfe", b"\xce\xfa\xed\xfe", b"\xfe\xed\xfa\xcf",
                  b"\xfe\xed\xfa\xce", b"\xca\xfe\xba\xbe")


class NotLLVMError(ValueError):
    """A file that is not a libLLVM shared library (or whose version cannot be read)."""


def library_major(path: str) -> int:
    """The major version of the libLLVM at ``path``, read from the library itself (the
    ``LLVM version X.Y.Z`` string it embeds), not from its file name, and without
    loading it; :class:`NotLLVMError` if it is no libLLVM."""
    real = os.path.realpath(path)
    st = os.stat(real)
    return _major_in_file(real, st.st_size, st.st_mtime_ns)


@functools.lru_cache(maxsize=None)
def _major_in_file(real: str, size: int, mtime_ns: int) -> int:
    try:
        with open(real, "rb") as f:
            if f.read(4) not in _LIBRARY_MAGIC:
                raise NotLLVMError(f"{real} is not a shared library")
            with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as m:
                at = m.find(_VERSION_MARK)
                text = m[at + len(_VERSION_MARK):at + len(_VERSION_MARK) + 16] if at >= 0 else b""
    except (OSError, ValueError) as exc:
        if isinstance(exc, NotLLVMError):
            raise
        raise NotLLVMError(f"{real} cannot be read ({exc})") from exc
    match = re.match(rb"(\d+)\.\d+", text)
    if match is None:
        raise NotLLVMError(f"{real} is a shared library without an LLVM version string (not libLLVM)")
    return int(match.group(1))


def _major_or_none(path: str) -> int | None:
    try:
        return library_major(path)
    except (OSError, NotLLVMError):
        return None


def candidates() -> list[tuple[str, int | None]]:
    """All libLLVM files found in the usual places, with their major version."""
    seen: dict[str, tuple[str, int | None]] = {}
    for pattern in SEARCH_GLOBS:
        for path in glob.glob(pattern):
            if not os.path.isfile(path):
                continue
            real = os.path.realpath(path)
            if real not in seen:
                seen[real] = (path, _major_or_none(real))
    return sorted(seen.values(), key=lambda pv: (pv[1] or 0, pv[0]), reverse=True)


def _loadable(path: str) -> bool:
    try:
        ctypes.CDLL(path)
    except OSError:
        return False
    return True


def find_libllvm() -> LLVMChoice:
    """Return the libLLVM Dr.Jit should use; raise :class:`LLVMNotFoundError` if none.

    A user-set ``DRJIT_LIBLLVM_PATH`` wins, but is still checked for existence, version
    (read from the library, whatever its name) and loading, so the user gets a clear
    message instead of an LLVM abort.
    """
    found = candidates()
    user = os.environ.get(ENV_VAR)
    if user:
        return LLVMChoice(user, _check_user_library(user, found), "environment")
    for path, major in found:
        if major is not None and major >= MIN_LLVM_MAJOR and _loadable(path):
            return LLVMChoice(path, major, "search")
    seen = ", ".join(f"{p} ({v})" for p, v in found) or "none"
    raise LLVMNotFoundError(f"no libLLVM >= {MIN_LLVM_MAJOR} found (seen: {seen}). " + INSTALL_HINT, found)


def _check_user_library(user: str, found) -> int:
    """The major version of a user-named libLLVM; refuse one Dr.Jit cannot use."""
    if not os.path.isfile(user):
        raise LLVMNotFoundError(f"{ENV_VAR}={user!r} does not exist. " + INSTALL_HINT, found)
    try:
        major = library_major(user)
    except NotLLVMError as exc:
        raise LLVMNotFoundError(f"{ENV_VAR}={user!r}: {exc}. " + INSTALL_HINT, found) from None
    if major < MIN_LLVM_MAJOR:
        raise LLVMNotFoundError(f"{ENV_VAR}={user!r} is libLLVM {major} (read from the library). " + INSTALL_HINT,
                                found)
    if not _loadable(user):
        raise LLVMNotFoundError(f"{ENV_VAR}={user!r} (libLLVM {major}) cannot be loaded here. " + INSTALL_HINT,
                                found)
    return major


def configure() -> LLVMChoice:
    """Point Dr.Jit at the chosen libLLVM (must run before ``import drjit``)."""
    choice = find_libllvm()
    os.environ[ENV_VAR] = choice.path
    return choice
