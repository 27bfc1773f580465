"""The shipped example missions: the paper's cases, as package data."""

from __future__ import annotations

from importlib import resources
from pathlib import Path


def names() -> list[str]:
    """Names of the shipped examples, sorted."""
    return sorted(p.name[:-5] for p in resources.files(__name__).iterdir()
                  if p.name.endswith(".toml"))


def read_bytes(name: str) -> bytes:
    return resources.files(__name__).joinpath(f"{name}.toml").read_bytes()


def summary(name: str) -> str:
    """The first comment line of the example file."""
    first = read_bytes(name).decode("utf-8").splitlines()[0]
    return first.lstrip("# ").strip()


def path(name: str) -> Path:
    """A filesystem path of the example (package data is installed as files)."""
    return Path(str(resources.files(__name__).joinpath(f"{name}.toml")))
