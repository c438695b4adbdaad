"""AgentBook frames: rows, sizes and classes follow the frame's ids and the book."""

from __future__ import annotations

import numpy as np

from envs.traffic import AgentBook
from sim.runner import AgentStatic, FrameState


def _static(vid: str, length: float, cls: int = 1) -> AgentStatic:
    return AgentStatic(vid, cls, (length, 2.0, 1.5), (), False, "car")


def _frame(ids: tuple[str, ...], departed=()) -> FrameState:
    n = len(ids)
    return FrameState(
        time_s=1.0,
        ids=ids,
        xyz_m=np.arange(3.0 * n).reshape(n, 3),
        yaw_rad=np.arange(n, dtype=np.float64),
        speed_mps=np.arange(n, dtype=np.float64) + 10.0,
        road_ids=tuple(f"e{v}" for v in ids),
        departed=tuple(departed),
    )


def test_frames_follow_ids_and_book():
    book = AgentBook()
    f = _frame(("a", "ego", "b"), [_static("a", 4.0), _static("b", 9.0, 2)])
    book.update(f)
    for _ in range(2):  # the second call reuses the rows
        fr = book.frame(f, "ego")
        assert fr.ids == ("a", "b")
        np.testing.assert_array_equal(fr.xy_m, [[0.0, 1.0], [6.0, 7.0]])
        np.testing.assert_array_equal(fr.speed_mps, [10.0, 12.0])
        np.testing.assert_array_equal(fr.length_m, [4.0, 9.0])
        np.testing.assert_array_equal(fr.agent_class, [1, 2])
        assert fr.road_ids == ("ea", "eb")
    g = _frame(("a", "c"))  # c is not in the book yet
    assert book.frame(g, "ego").ids == ("a",)
    book.update(_frame(("a", "c"), [_static("c", 5.0)]))
    fr = book.frame(g, "ego")
    assert fr.ids == ("a", "c") and fr.road_ids == g.road_ids
    np.testing.assert_array_equal(fr.length_m, [4.0, 5.0])
    assert book.frame(_frame(()), "ego").xy_m.shape == (0, 2)


def test_history_tracks_place_each_agent_in_its_row():
    from envs.traffic import History

    book, hist = AgentBook(), History(4)
    f1 = _frame(("a", "b"), [_static("a", 4.0), _static("b", 9.0)])
    book.update(f1)
    hist.push(book.frame(f1, "ego"), None)
    f2 = _frame(("b", "c"), [_static("c", 5.0)])
    book.update(f2)
    hist.push(book.frame(f2, "ego"), None)
    xy, yaw, valid = hist.tracks(["c", "a", "b", "x"], 3)
    np.testing.assert_array_equal(valid, [[0, 0, 1], [0, 1, 0], [0, 1, 1], [0, 0, 0]])
    np.testing.assert_array_equal(xy[1, 1], [0.0, 1.0])  # a, first frame, row 0
    np.testing.assert_array_equal(xy[2, 1:], [[3.0, 4.0], [0.0, 1.0]])  # b moved rows
    np.testing.assert_array_equal(xy[0, 2], [3.0, 4.0])
    assert yaw[2, 1] == 1.0 and yaw[2, 2] == 0.0 and not xy[3].any()


def test_frame_road_ids_follow_the_kept_rows():
    book = AgentBook()
    book.update(_frame(("a", "b"), [_static("a", 4.0), _static("b", 4.0)]))
    cases = {
        ("a", "ego", "b"): ("ea", "eb"),  # several kept rows
        ("ego", "a"): ("ea",),  # one
        ("ego",): (),  # none
        ("x", "ego"): (),  # none known
        ("b", "a"): ("eb", "ea"),  # every row, in the frame's order
    }
    for ids, want in cases.items():
        fr = book.frame(_frame(ids), "ego")
        assert fr.road_ids == want, ids
        assert isinstance(fr.road_ids, tuple)
