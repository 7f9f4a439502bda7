"""Each renamed name keeps working for one release: it warns (DeprecationWarning naming the new one) and is the new object."""

from __future__ import annotations

import importlib

import pytest

import shieldgame.seats as seats

ALIASES = [
    (module, old, new)
    for module in ("shieldgame.game", "shieldgame.multi_game")
    for old, new in (("LEFT", "DEPARTED"), ("learner_names", "learner_seats"), ("shield_names", "shield_seats"))
]


@pytest.mark.parametrize(("module", "old", "new"), ALIASES)
def test_a_deprecated_alias_warns_and_is_the_new_object(module: str, old: str, new: str) -> None:
    mod = importlib.import_module(module)
    with pytest.warns(DeprecationWarning, match=rf"{module}\.{old} is deprecated.*shieldgame\.seats\.{new}"):
        value = getattr(mod, old)
    assert value is getattr(seats, new)
    assert old not in mod.__all__  # a star import neither warns nor brings the old name


def test_a_from_import_of_an_alias_warns_and_an_unknown_name_is_still_an_attribute_error() -> None:
    with pytest.warns(DeprecationWarning, match="use shieldgame.seats.DEPARTED"):
        from shieldgame.game import LEFT
    with pytest.warns(DeprecationWarning, match="use shieldgame.seats.shield_seats"):
        from shieldgame.multi_game import shield_names
    assert LEFT is seats.DEPARTED and shield_names is seats.shield_seats
    for module in ("shieldgame.game", "shieldgame.multi_game"):
        with pytest.raises(AttributeError, match="no_such_name"):
            _ = importlib.import_module(module).no_such_name


def test_the_new_seat_names() -> None:
    assert seats.DEPARTED == -1
    assert seats.learner_seats(1) == ["learner"] and seats.shield_seats(1) == ["shield"]
    assert seats.learner_seats(3) == ["learner_0", "learner_1", "learner_2"]
    assert seats.shield_seats(2) == ["shield_0", "shield_1"]
