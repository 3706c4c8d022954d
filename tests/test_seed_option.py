"""`--seed`: numbers, comma lists and a-b ranges, checked before anything is expanded."""

from __future__ import annotations

import pytest

from safecli.validation import MAX_SEEDS, BadInput, seed_values


def test_numbers_lists_and_ranges_give_each_seed_once_in_order():
    assert seed_values(["1000-1003,7", "2", "1001"]) == [1000, 1001, 1002, 1003, 7, 2]
    assert seed_values([5]) == [5]  # the API passes integers
    assert seed_values(None) is None and seed_values([]) is None


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("5-3", "runs backwards"),
        ("x", "not a seed"),
        ("-1", "not a seed"),
        ("1,,2", "not a seed"),
        ("0-99999999999", "between 0 and"),
        (f"0-{MAX_SEEDS}", f"at most {MAX_SEEDS} seeds"),  # refused before it is expanded
    ],
)
def test_a_bad_seed_is_one_line(value, message):
    with pytest.raises(BadInput, match=message) as e:
        seed_values([value])
    assert "\n" not in str(e.value)
