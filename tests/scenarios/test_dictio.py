"""The one strict key check behind every config loader."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from scenarios.dictio import check_fields, check_keys, unknown_keys_message


@dataclass(frozen=True)
class _Cfg:
    duration_s: float = 1.0
    warmup_s: float = 0.0


def test_message_names_the_keys_the_allowed_ones_and_where():
    msg = unknown_keys_message(["zz", "durration_s"], ["warmup_s", "duration_s"], "keys", "a.json")
    assert msg == (
        "a.json: unknown keys ['durration_s', 'zz'] (did you mean 'duration_s' for "
        "'durration_s'?); known: ['duration_s', 'warmup_s']"
    )
    assert (
        unknown_keys_message(["x"], ["duration_s"]) == "unknown key(s) ['x']; known: ['duration_s']"
    )


def test_check_keys_raises_the_given_error_and_passes_known_keys():
    class MyError(ValueError):
        pass

    check_keys({"a": 1}, ("a", "b"))
    with pytest.raises(MyError, match=r"^reset: unknown option\(s\) \['c'\]; known: \['a', 'b'\]$"):
        check_keys({"c": 1}, ("b", "a"), "option(s)", "reset", MyError)


def test_check_fields_uses_the_class_name_and_returns_the_fields():
    assert sorted(check_fields(_Cfg, {"warmup_s": 2.0})) == ["duration_s", "warmup_s"]
    with pytest.raises(
        ValueError, match=r"^record: unknown _Cfg keys \['warmup'\] \(did you mean 'warmup_s'\?\)"
    ):
        check_fields(_Cfg, {"warmup": 2.0}, where="record")
