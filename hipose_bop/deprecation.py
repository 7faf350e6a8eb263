"""Old spellings kept for one release: the one way the package deprecates a name.

Three shapes of a rename, each warning with a ``DeprecationWarning`` that names the new spelling and
points at the caller's line:

- :func:`deprecated_alias`: an old module-level function that now calls its replacement
  (``train.config.dict_to_config`` -> ``TrainConfig.from_dict``);
- :func:`renamed_keywords`: a function, or a dataclass's ``__init__``, that still takes an old keyword
  (``RunConfig(dataset_root=...)`` -> ``datasets_root=``);
- :func:`renamed_attribute`: a read-only property under the old attribute name.

Floor 0 (standard library only), so that every floor can use it.
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Callable
from typing import Any, ParamSpec, TypeVar

__all__ = ["deprecated_alias", "renamed_keywords", "renamed_attribute", "warn_deprecated"]

P = ParamSpec("P")
R = TypeVar("R")
T = TypeVar("T")

_REMOVAL = "is deprecated and will be removed in the next release"


def warn_deprecated(old: str, new: str, stacklevel: int = 2) -> None:
    """Warn that ``old`` is deprecated in favour of ``new`` (``stacklevel`` 2: the caller's caller)."""
    warnings.warn(f"{old} {_REMOVAL}: use {new}", DeprecationWarning, stacklevel=stacklevel + 1)


def deprecated_alias(replacement: Callable[P, R], old: str, new: str) -> Callable[P, R]:
    """A function named ``old`` that warns, then calls ``replacement`` (spelled ``new`` in the warning)
    with the same arguments: the thin alias of a renamed function."""

    @functools.wraps(replacement)
    def alias(*args: P.args, **kwargs: P.kwargs) -> R:
        warn_deprecated(f"{old}()", f"{new}()")
        return replacement(*args, **kwargs)

    alias.__name__ = alias.__qualname__ = old.rsplit(".", 1)[-1]
    alias.__doc__ = f"Deprecated alias of :func:`{new}` (removed in the next release)."
    return alias


def _rename_keywords(func: Callable[..., Any], where: str, renames: dict[str, str]) -> Callable[..., Any]:
    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        for old, new in renames.items():
            if old in kwargs:
                if new in kwargs:
                    raise TypeError(f"{where}() got both {new!r} and its deprecated spelling {old!r}")
                warn_deprecated(f"{where}({old}=...)", f"{new}=")
                kwargs[new] = kwargs.pop(old)
        return func(*args, **kwargs)

    return wrapper


def renamed_keywords(**renames: str) -> Callable[[T], T]:
    """Decorator: the function (or the class's ``__init__``, e.g. a dataclass's) also takes the old
    keywords ``old=new`` of ``renames``, each with a DeprecationWarning; both spellings at once are a
    TypeError, as a repeated keyword is."""

    def decorate(target: T) -> T:
        if isinstance(target, type):
            init = target.__init__  # type: ignore[misc]  # the class's own __init__, wrapped below
            target.__init__ = _rename_keywords(init, target.__name__, renames)  # type: ignore[misc]
            return target
        if not callable(target):
            raise TypeError(f"renamed_keywords decorates a function or a class, not {target!r}")
        return _rename_keywords(target, getattr(target, "__qualname__", repr(target)), renames)  # type: ignore[return-value]

    return decorate


def renamed_attribute(old: str, new: str) -> property:
    """A read-only property ``old`` that warns and returns the attribute ``new`` (for a class body:
    ``dataset_root = renamed_attribute("dataset_root", "datasets_root")``; not a dataclass field)."""

    def read(self: Any) -> Any:
        warn_deprecated(f"{type(self).__name__}.{old}", f".{new}")
        return getattr(self, new)

    return property(read, doc=f"Deprecated spelling of ``{new}`` (removed in the next release).")
