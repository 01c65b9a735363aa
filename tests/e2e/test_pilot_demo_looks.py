"""``demo pilot``'s training looks: each recording on another floor and tape (issue 30)."""

from __future__ import annotations

from pathlib import Path

from edgedrive.pipelines.pilot_demo import TRAIN_LOOKS, _look, world_with_look
from edgedrive.sim.world import load_world


def test_a_look_changes_floor_and_tape_and_keeps_the_geometry(tmp_path):
    base = load_world("oval")
    assert world_with_look("oval", 0, tmp_path) == "oval"  # look 0: the world itself
    path = world_with_look("oval", 3, tmp_path)
    assert Path(path).stem == "oval"  # session names come from the stem
    w = load_world(path)
    texture, floor, tape = TRAIN_LOOKS[3]
    assert w.floor.texture.value == texture and tuple(w.floor.color) == floor
    assert tuple(w.line.color) == tape
    assert w.line.waypoints == base.line.waypoints and w.floor.size == base.floor.size


def test_two_worlds_use_every_look_and_keep_their_own_once():
    looks = [[_look(i, j) for j in range(5)] for i in range(2)]
    assert [row[0] for row in looks] == [0, 0]
    assert set(looks[0][1:]) | set(looks[1][1:]) == set(range(1, len(TRAIN_LOOKS)))
