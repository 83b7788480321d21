"""Under mutmut only (tools/mutate_py.py, the fmu layer): the package copy
a pythonfmu FMU carries (``fjr_fmu_<hash>``, imported into the test's own
interpreter when an FMU is instantiated there) is made of the mutated
sources, trampolines included, but a trampoline switches its mutant on only
where the function's ``__module__`` is the mutant's module
(``fjr_fmu.fmu.state``), never ``fjr_fmu_<hash>.fmu.state``. An import hook
names the copy's functions after the package they were copied from, as it
imports them: the code an FMU runs is then tested under each mutant, and
mutmut's stats credit the tests that reached it through an FMU."""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import re
import sys
import types

_COPY = re.compile(r"fjr_fmu_[0-9a-f]{12}")


def _functions(value, seen):
    """The plain functions of a module's attribute (a function, a class's methods)."""
    if id(value) in seen:
        return
    seen.add(id(value))
    if isinstance(value, types.FunctionType):
        yield value
        wrapped = getattr(value, "__wrapped__", None)
        if isinstance(wrapped, types.FunctionType):
            yield from _functions(wrapped, seen)
    elif isinstance(value, (staticmethod, classmethod)):
        yield from _functions(value.__func__, seen)
    elif isinstance(value, property):
        for f in (value.fget, value.fset, value.fdel):
            if f is not None:
                yield from _functions(f, seen)
    elif isinstance(value, dict):                     # mutmut's dict of a function's mutants
        for item in value.values():
            yield from _functions(item, seen)
    elif isinstance(value, type):
        for item in list(vars(value).values()):
            yield from _functions(item, seen)


def rename(module) -> None:
    """The functions ``module`` (of a copy) defines, named after the package's module."""
    copied = module.__name__
    real = "fjr_fmu" + copied[len(copied.partition(".")[0]):]
    seen: set[int] = set()
    for value in list(vars(module).values()):
        for f in _functions(value, seen):
            if f.__module__ == copied:
                f.__module__ = real


class _Loader(importlib.abc.Loader):
    def __init__(self, inner):
        self.inner = inner

    def create_module(self, spec):
        return self.inner.create_module(spec)

    def exec_module(self, module):
        self.inner.exec_module(module)
        rename(module)


class _Finder(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if not _COPY.fullmatch(name.partition(".")[0]):
            return None
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        if spec is not None and spec.loader is not None and hasattr(spec.loader, "exec_module"):
            spec.loader = _Loader(spec.loader)
        return spec


def install() -> None:
    """The hook, once per process; a copy imported before it is renamed now."""
    if not any(isinstance(f, _Finder) for f in sys.meta_path):
        sys.meta_path.insert(0, _Finder())
    for name, module in list(sys.modules.items()):
        if _COPY.fullmatch(name.partition(".")[0]) and module is not None:
            rename(module)
