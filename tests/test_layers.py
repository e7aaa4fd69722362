"""The package's layout: the old flat module paths still import (deprecated), as the
same module objects, so that patches, pickles and old plugins keep working."""

from __future__ import annotations

import importlib
import importlib.util
import warnings

import pytest

from cyberplayer import _compat


def test_an_old_module_path_is_the_new_module() -> None:
    import cyberplayer.game.engine as new

    with pytest.warns(DeprecationWarning, match="cyberplayer.game.engine"):
        old = importlib.import_module("cyberplayer.engine")
    assert old is new
    assert old.__spec__.name == "cyberplayer.game.engine"  # its own spec, not the alias's


def test_a_submodule_of_an_old_package_is_not_loaded_twice() -> None:
    import cyberplayer.learn.config as new

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        old = importlib.import_module("cyberplayer.agents.config")
    assert old is new
    assert old.DQNConfig is new.DQNConfig


def test_every_old_path_names_a_module_that_exists() -> None:
    for old, new in _compat.OLD_PATHS.items():
        assert importlib.util.find_spec(new) is not None, (old, new)
