"""Modules callable as their main function: ``es.sweep(...)`` is ``esail_jax.sweep.sweep(...)``.

So the package attribute ``esail_jax.sweep`` is the module itself (``import
esail_jax.sweep as m`` gives the module) and still reads as a function call.
"""

import sys
import types


class _CallableModule(types.ModuleType):
    def __call__(self, *args, **kwargs):
        return getattr(self, self.__name__.rpartition(".")[2])(*args, **kwargs)


def make_callable(name):
    """Make module ``name`` callable as its function of the same (last) name."""
    sys.modules[name].__class__ = _CallableModule
