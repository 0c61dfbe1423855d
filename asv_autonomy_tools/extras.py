"""The optional extras the tools need beyond the product's base install, and the one-line error
when one is missing: checked before a command starts work, so nothing is lost to it."""

from __future__ import annotations

import importlib.util

# extra -> the modules it provides (pyproject.toml's [project.optional-dependencies])
EXTRAS: dict[str, tuple[str, ...]] = {
    "plot": ("matplotlib",),
    "bench": ("tqdm", "matplotlib"),
}
# a top-level module -> the extra that installs it (for a missing module met later than the check)
EXTRA_OF: dict[str, str] = {"matplotlib": "plot", "mpl_toolkits": "plot", "tqdm": "bench"}


class MissingExtra(Exception):
    """A tool needs an extra that is not installed; the message is the one line to print."""


def install_hint(extra: str) -> str:
    return f"pip install -e '.[{extra}]'"


def missing_modules(extra: str) -> list[str]:
    return [m for m in EXTRAS[extra] if not _importable(m)]


def require(what: str, extra: str) -> None:
    """Raise :class:`MissingExtra` naming ``extra`` when one of its modules is not installed."""
    missing = missing_modules(extra)
    if missing:
        raise MissingExtra(f"error: {what} needs {', '.join(missing)}, from the [{extra}] extra: "
                           f"{install_hint(extra)}")


def message_for(exc: ModuleNotFoundError, what: str) -> str | None:
    """The one line for an extra's module found missing during a command, else None."""
    extra = EXTRA_OF.get((exc.name or "").split(".")[0])
    if extra is None:
        return None
    return f"error: {what} needs {exc.name.split('.')[0]}, from the [{extra}] extra: {install_hint(extra)}"


def _importable(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):        # a module blocked in sys.modules (None) or broken
        return False
