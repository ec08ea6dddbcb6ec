"""A plug-in model (``--model package.module:Class``) whose failures are the user's.

Why: a plug-in is the user's code; when it raises (or calls ``sys.exit``) the user should
read one line naming the model and the method, exit 2, not "internal error ... please
report it" (which asks us to debug their code) nor a silent exit 7.
"""
from __future__ import annotations

import functools
from typing import Any, Callable

from sumo_pf.errors import InputError


def _failure(model: str, where: str, exc: BaseException) -> InputError:
    if isinstance(exc, SystemExit):
        what = f"called exit({exc.code!r})"
    else:
        what = f"raised {type(exc).__name__}: {exc}"
    return InputError(f"model {model!r} {what} in {where}")


class Guarded:
    """``obj`` with every method call's failure turned into :class:`InputError`."""

    def __init__(self, obj: Any, model: str) -> None:
        self._obj = obj
        self._model = model

    @property
    def name(self) -> str:
        """The plug-in's own name, or what was typed (as an unguarded plug-in reports)."""
        return getattr(self._obj, "name", self._model)

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):  # never forward dunders (pickle, copy) or our own slots
            raise AttributeError(name)
        value = getattr(self._obj, name)
        if name == "accelerations" and callable(value):
            return _finite(_guard(value, self._model, "accelerations()"), self._model)
        return _guard(value, self._model, f"{name}()") if callable(value) else value


def _finite(fn: Callable[..., Any], model: str) -> Callable[..., Any]:
    """Refuse a non-finite acceleration naming the plug-in as typed (``pkg.mod:Class``):
    its own ``name`` attribute may say nothing about where it came from."""
    import numpy as np

    @functools.wraps(fn)
    def call(inp: Any) -> Any:
        acc = fn(inp)
        try:
            with np.errstate(invalid="ignore"):
                bad = ~np.isfinite(np.asarray(acc, dtype=float))
        except (TypeError, ValueError) as exc:
            raise InputError(f"model {model!r} returned no array of numbers from "
                             f"accelerations(): {exc}") from None
        if bad.any():
            raise InputError(f"model {model!r} returned a non-finite acceleration at step "
                             f"{getattr(inp, 'step', '?')} (from accelerations())")
        return acc
    return call


def _guard(fn: Callable[..., Any], model: str, where: str) -> Callable[..., Any]:
    @functools.wraps(fn)
    def call(*a: Any, **kw: Any) -> Any:
        try:
            return fn(*a, **kw)
        except (InputError, KeyboardInterrupt):
            raise
        except (Exception, SystemExit) as exc:
            raise _failure(model, where, exc) from None
    return call


def load(name: str, **options: Any) -> Any:
    """A ``package.module:Class`` model built by :func:`sumo_pf.evaluation.controllers.make`
    and guarded (its failures are one-line errors); any other name comes back as it is, for
    :func:`sumo_pf.evaluation.prediction.predict` to build as always."""
    from sumo_pf.evaluation.controllers import make

    if ":" not in name:
        return name
    try:
        obj = make(name, **options)
    except (InputError, KeyboardInterrupt):
        raise
    except (Exception, SystemExit) as exc:
        raise _failure(name, "its constructor (or import)", exc) from None
    return Guarded(obj, name)
