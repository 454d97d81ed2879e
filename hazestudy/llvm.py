"""Locate a libLLVM that Dr.Jit's LLVM backend can use.

Dr.Jit 1.5 with libLLVM 15 (Debian 12's default) aborts every ``volpath`` render
("LLVM ERROR: Cannot select ... fminimum"); version 16 or newer works. Machines may
carry several versions, so we pick the newest suitable one, unless the user has set
``DRJIT_LIBLLVM_PATH`` themselves.
"""

from __future__ import annotations

import ctypes
import glob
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


def _major_from_name(path: str) -> int | None:
    name = os.path.basename(path)
    m = re.search(r"libLLVM(?:-|\.so\.)(\d+)", name)
    if m is None:
        m = re.search(r"llvm-(\d+)", path)
    return int(m.group(1)) if m else None


def candidates() -> list[tuple[str, int | None]]:
    """All libLLVM files found in the usual places, with their major version."""
    seen: dict[str, tuple[str, int | None]] = {}
    for pattern in SEARCH_GLOBS:
        for path in glob.glob(pattern):
            if not os.path.isfile(path):
                continue
            real = os.path.realpath(path)
            if real not in seen:
                seen[real] = (path, _major_from_name(path) or _major_from_name(real))
    return sorted(seen.values(), key=lambda pv: (pv[1] or 0, pv[0]), reverse=True)


def _loadable(path: str) -> bool:
    try:
        ctypes.CDLL(path)
    except OSError:
        return False
    return True


def find_libllvm() -> LLVMChoice:
    """Return the libLLVM Dr.Jit should use; raise :class:`LLVMNotFoundError` if none.

    A user-set ``DRJIT_LIBLLVM_PATH`` wins, but is still checked for existence and
    version, so the user gets a clear message instead of an LLVM abort.
    """
    found = candidates()
    user = os.environ.get(ENV_VAR)
    if user:
        if not os.path.isfile(user):
            raise LLVMNotFoundError(f"{ENV_VAR}={user!r} does not exist. " + INSTALL_HINT, found)
        major = _major_from_name(user) or _major_from_name(os.path.realpath(user))
        if major is not None and major < MIN_LLVM_MAJOR:
            raise LLVMNotFoundError(
                f"{ENV_VAR}={user!r} is libLLVM {major}. " + INSTALL_HINT, found
            )
        return LLVMChoice(user, major, "environment")
    for path, major in found:
        if major is not None and major >= MIN_LLVM_MAJOR and _loadable(path):
            return LLVMChoice(path, major, "search")
    seen = ", ".join(f"{p} ({v})" for p, v in found) or "none"
    raise LLVMNotFoundError(f"no libLLVM >= {MIN_LLVM_MAJOR} found (seen: {seen}). " + INSTALL_HINT, found)


def configure() -> LLVMChoice:
    """Point Dr.Jit at the chosen libLLVM (must run before ``import drjit``)."""
    choice = find_libllvm()
    os.environ[ENV_VAR] = choice.path
    return choice
