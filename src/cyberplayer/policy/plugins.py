"""A policy named on the command line: ``module:attribute`` (:func:`policy_from_spec`)."""

from __future__ import annotations

from typing import Any

from cyberplayer.core.errors import CyberplayerError
from cyberplayer.policy.protocol import Policy, _first_line, check_policy

__all__ = ["policy_from_spec"]


def policy_from_spec(spec: str) -> Policy:
    """The policy named by ``module:attribute``: a :class:`Policy` object, or a class or
    zero-argument function returning one (called once), checked by :func:`check_policy`.

    The module is imported by name, the current folder searched first (as ``python -m``
    does); ``attribute`` may be dotted (``module:Class.create``).

    Raises
    ------
    CyberplayerError
        One line: a malformed spec, a module that cannot be imported (or fails while
        importing), a missing attribute, a factory that fails, an object that is not a
        usable Policy.

    Examples
    --------
    >>> policy_from_spec("cyberplayer.policy:ACTIONS")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    cyberplayer.core.errors.CyberplayerError: cyberplayer.policy:ACTIONS: 'ndarray' object ...
    """
    import importlib
    import inspect
    import os
    import sys

    module_name, _, attr = (part.strip() for part in spec.partition(":"))
    if not module_name or not attr:
        raise CyberplayerError(
            f"a policy is named module:attribute (e.g. sb3_policy:make_policy), got {spec!r}"
        )
    if "" not in sys.path and os.getcwd() not in sys.path:
        sys.path.insert(0, os.getcwd())
    try:
        obj: Any = importlib.import_module(module_name)
    except (Exception, SystemExit) as exc:  # ImportError, or whatever the module raises
        verb = "cannot import" if isinstance(exc, ImportError) else "error while importing"
        raise CyberplayerError(
            f"{spec}: {verb} module {module_name!r} ({_first_line(exc)})"
        ) from None
    parts = attr.split(".")
    for k, part in enumerate(parts):
        if not hasattr(obj, part):
            owner = ":".join([module_name, ".".join(parts[:k])]) if k else module_name
            raise CyberplayerError(f"{spec}: {owner!r} has no attribute {part!r}")
        obj = getattr(obj, part)
    if inspect.isclass(obj) or (callable(obj) and not isinstance(obj, Policy)):
        try:
            obj = obj()
        except (Exception, SystemExit) as exc:  # a plugin's sys.exit() is its failure too
            raise CyberplayerError(
                f"{spec}: the policy factory {attr}() failed ({_first_line(exc)})"
            ) from None
    return check_policy(obj, spec)
