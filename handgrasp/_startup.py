"""Start-up of the command line: modules that are imported but never used, deferred.

``import trimesh`` and ``import scipy.sparse`` import more than a command
uses. Two chains cost a command a measurable part of its start-up without ever
being used by it:

- scipy's array-API layer (``scipy._lib.array_api_compat.numpy``, imported by
  ``scipy.sparse``) copies every public attribute of ``numpy``, and reading
  ``numpy.f2py`` and ``numpy.testing`` imports those packages (f2py's Fortran
  parser, ``unittest``, ``email``, ...);
- ``trimesh.voxel`` imports ``scipy.ndimage``, whose import rewrites the
  docstrings of its functions (scipy's array-API decorator parses each one).

:func:`defer` puts a placeholder module in ``sys.modules`` for each of them
(only those not yet imported): the import statements that name them succeed
without running them, and the first attribute read of a placeholder (any
attribute the module defines) imports the real module into it, so code that
does use them gets the whole module, only later. The command line calls it
when it starts as a program (``main()`` without arguments) for a command
that loads an object (:func:`prepare`), not when a caller runs ``main(argv)``
in its own process.

Not :class:`importlib.util.LazyLoader`: its modules load on the first read
of any attribute, ``__spec__`` included, and an ``import`` statement naming
a module already in ``sys.modules`` reads ``__spec__``, so trimesh's own
import statements would load them at start-up (tried: no module stayed
deferred). The placeholder here answers ``__spec__`` and its other module
attributes without loading.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import sys
import threading
import types

#: Modules imported during start-up but not used by any command.
DEFERRED = ("numpy.f2py", "numpy.testing", "scipy.ndimage")

_LOCK = threading.RLock()


class _Deferred(types.ModuleType):
    """A module whose code runs on the first read of an attribute it does not have yet."""

    def __getattr__(self, name: str) -> object:
        # Only called for attributes the placeholder lacks: its own ``__spec__``,
        # ``__name__``, ``__path__``, ... are answered without loading.
        if name == "__path__":  # a plain module has none; the import system asks
            raise AttributeError(name)
        self._load()
        return getattr(self, name)

    def __dir__(self) -> list[str]:
        self._load()
        return sorted(self.__dict__)

    def _load(self) -> None:
        with _LOCK:
            if type(self) is _Deferred:  # not loaded yet (by another thread either)
                # From now on an ordinary module (its attributes read without this hook).
                self.__class__ = types.ModuleType  # type: ignore[assignment]
                spec = self.__spec__
                assert spec is not None and spec.loader is not None
                try:
                    spec.loader.exec_module(self)
                except BaseException:
                    sys.modules.pop(spec.name, None)  # a later import tries afresh
                    raise


def defer(names: tuple[str, ...] = DEFERRED) -> list[str]:
    """Put placeholders for ``names`` in ``sys.modules``; returns those deferred.

    A name already imported, not installed, or whose parent package is not
    imported yet is left alone (the parent's attribute must be set, since a
    package such as numpy answers its missing attributes by importing them).
    """
    done = []
    for name in names:
        parent, _, child = name.rpartition(".")
        if name in sys.modules or (parent and parent not in sys.modules):
            continue
        path = getattr(sys.modules[parent], "__path__", None) if parent else None
        if parent and path is None:
            continue
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        if spec is None or spec.loader is None:
            continue
        module = _Deferred(name)
        module.__spec__ = spec
        module.__loader__ = spec.loader
        module.__file__ = spec.origin
        if spec.submodule_search_locations is not None:
            module.__path__ = list(spec.submodule_search_locations)
            module.__package__ = name
        else:
            module.__package__ = parent
        sys.modules[name] = module
        if parent:
            setattr(sys.modules[parent], child, module)
        done.append(name)
    return done


def prepare() -> list[str]:
    """Import numpy and the (lazy) scipy package, then :func:`defer` the unused modules.

    For commands that import numpy and scipy anyway; the parents first, so
    that the placeholders can be set as their attributes.
    """
    import numpy  # noqa: F401
    import scipy  # noqa: F401

    return defer()
