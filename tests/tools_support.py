"""Tests that need a program or an optional module: skip with the reason and the fix on a machine
without it, fail where every tool is required.

CI (``.ci/run``) installs every tool the suite uses (socat, gcc-arm-none-eabi, gcc-multilib, g++,
the ``[test]`` extras) and sets ``OMNISTREAM_REQUIRE_VCAN=1``: there a missing tool is a broken
install, so :func:`require_tool` and :func:`require_module` fail instead of skipping.  Elsewhere (a
fresh clone, ``pip install '.[test]'``, no socat) the test skips with one line naming the tool and
the command that installs it.
"""

from __future__ import annotations

import importlib
import os
import shutil
import subprocess
from types import ModuleType

import pytest

REQUIRE_ENV = "OMNISTREAM_REQUIRE_VCAN"


def required() -> bool:
    """Whether every tool is required here (CI)."""
    return os.environ.get(REQUIRE_ENV) == "1"


def missing(reason: str) -> None:
    """Skip the running test (or, at import, the module) with ``reason``; fail it under
    OMNISTREAM_REQUIRE_VCAN=1."""
    if required():
        pytest.fail(f"{reason}; {REQUIRE_ENV}=1 (CI) requires it", pytrace=False)
    pytest.skip(reason, allow_module_level=True)


def require_tool(name: str, fix: str) -> str:
    """The path of program ``name``; else skip (or fail when required) with ``fix``."""
    path = shutil.which(name)
    if path is None:
        missing(f"{name} not found (fix: {fix})")
        raise AssertionError("not reached")
    return path


def require_module(name: str, fix: str) -> ModuleType:
    """The imported module ``name``; else skip (or fail when required) with ``fix``."""
    try:
        return importlib.import_module(name)
    except ImportError:
        missing(f"no Python module {name} (fix: {fix})")
        raise AssertionError("not reached") from None


SOCAT_FIX = "apt install socat"
CC_FIX = "apt install gcc, or set CC to a C compiler"
ARM_GCC_FIX = "apt install gcc-arm-none-eabi libnewlib-arm-none-eabi"
MULTILIB_FIX = "apt install gcc-multilib"
GXX_FIX = "apt install g++"
TEST_EXTRAS_FIX = "pip install '.[test]'"


def require_m32() -> None:
    """gcc can build and link a 32-bit x86 program (gcc-multilib: its headers and libraries)."""
    require_tool("gcc", "apt install gcc")
    proc = subprocess.run(["gcc", "-m32", "-x", "c", "-", "-o", os.devnull], capture_output=True,
                          input="#include <stdio.h>\nint main(void) { return puts(\"\") < 0; }\n",
                          text=True)
    if proc.returncode != 0:
        missing(f"gcc -m32 cannot build a 32-bit program (fix: {MULTILIB_FIX})")


def require_socat() -> str:
    return require_tool("socat", SOCAT_FIX)


def require_cc() -> str:
    """The C compiler the emulator uses (``$CC``, else ``cc``)."""
    return require_tool(os.environ.get("CC", "cc"), CC_FIX)


def require_matplotlib() -> ModuleType:
    return require_module("matplotlib", "pip install '.[plot]'")


# fixtures (registered by tests/conftest.py): ``pytestmark = pytest.mark.usefixtures("cc_tool")``
@pytest.fixture()
def cc_tool() -> str:
    return require_cc()


@pytest.fixture()
def socat_tool() -> str:
    return require_socat()


@pytest.fixture()
def gcc_tool() -> str:
    return require_tool("gcc", "apt install gcc")
