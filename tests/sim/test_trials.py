"""Trials end to end through the CLI (a short run in CI time), mixes, bad input."""

from __future__ import annotations

import json
from types import SimpleNamespace

import pytest

from fruitloc.cli import main
from fruitloc.errors import InputError
from fruitloc.sim import (BASE_FROM_CAMERA, LOOK_OFFSETS_M, MAX_LOOKS, PAPER_MIX, PickingWorld,
                          TrialOptions, look_from, prepare_trial, run_trial, summarize,
                          trial_classes)

ARGS = ["simulate", "picking", "--trials", "3", "--seed", "0", "--mix", "uniform",
        "--segmenter", "color", "--image-size", "320x240"]


def test_trial_classes_follow_the_mix():
    classes = trial_classes(70, "paper")
    assert {c: classes.count(c) for c in PAPER_MIX} == PAPER_MIX
    assert trial_classes(8, "uniform").count("complete") == 2
    assert len(trial_classes(3, "paper")) == 3
    with pytest.raises(InputError, match="mix"):
        trial_classes(3, "mostly")
    with pytest.raises(InputError, match="n_trials"):
        trial_classes(0, "paper")


@pytest.fixture(scope="module")
def run_twice(tmp_path_factory):
    outs = []
    for k in range(2):
        out = tmp_path_factory.mktemp(f"run{k}")
        assert main([*ARGS, "--out", str(out)]) == 0
        outs.append(out)
    return outs


def _outcomes(out):
    rows = [json.loads(line) for line in (out / "trials.jsonl").read_text().splitlines()]
    return [(r["scene_seed"], r["target_id"], r["occlusion_class"], r["outcome"], r["failure"],
             r["located_error_mm"], r["grasp_lateral_mm"]) for r in rows]


def test_cli_run_writes_trials_and_summary(run_twice):
    out = run_twice[0]
    rows = [json.loads(line) for line in (out / "trials.jsonl").read_text().splitlines()]
    assert len(rows) == 3
    for r in rows:
        assert r["outcome"] in ("success", "failure")
        assert (r["failure"] is None) == (r["outcome"] == "success")
        assert r["occlusion_class"] in PAPER_MIX
    # seed 0's slight apple is picked: the run goes through locate, IK, plan and grasp
    success = [r for r in rows if r["outcome"] == "success"]
    assert success and success[0]["planning_ms"] is not None
    assert success[0]["grasp_lateral_mm"] <= 15
    summary = json.loads((out / "summary.json").read_text())
    assert summary["schema_version"] == 1 and summary["trials"] == 3
    assert set(summary["by_class"]) == set(PAPER_MIX)
    assert sum(summary["failures"].values()) + summary["successes"] == 3
    assert "| occlusion |" in (out / "summary.md").read_text()


def test_cli_run_is_deterministic(run_twice):
    assert _outcomes(run_twice[0]) == _outcomes(run_twice[1])


@pytest.mark.parametrize("extra, message", [
    (["--trials", "0"], "--trials"),
    (["--mix", "mostly"], "--mix"),
    (["--planner", "rrt"], "--planner"),
    (["--segmenter", "nope"], "--segmenter"),
    (["--looks", "6"], "--looks"),
])
def test_bad_arguments_exit_2(tmp_path, capsys, extra, message):
    with pytest.raises(SystemExit) as exc:
        main(["simulate", "picking", "--out", str(tmp_path / "o"), *extra])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert message in err[-1] and "Traceback" not in "\n".join(err)


def test_out_that_is_a_file_is_one_line_exit_2(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main([*ARGS[:4], "--out", str(f)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("fruitloc: error: expected --out as a folder")


def test_candidate_axes_start_with_the_axis_then_tilt_15_to_55_degrees_all_round():
    import numpy as np

    from fruitloc.sim._trials import N_TILT_AZIMUTHS, ROLLS_RAD, candidate_axes

    axis = np.array([1.0, 0.0, 0.0])
    axes = candidate_axes(axis)
    assert len(axes) == 1 + 5 * N_TILT_AZIMUTHS
    np.testing.assert_allclose(axes[0], axis)
    tilts = np.degrees(np.arccos(np.clip([a @ axis for a in axes], -1, 1)))
    for k, tilt in enumerate((15.0, 25.0, 35.0, 45.0, 55.0)):
        ring = slice(1 + k * N_TILT_AZIMUTHS, 1 + (k + 1) * N_TILT_AZIMUTHS)
        np.testing.assert_allclose(tilts[ring], tilt, atol=1e-9)
        # the ring's directions are spread evenly around the axis
        sides = np.array([a - (a @ axis) * axis for a in axes[ring]])
        angles = np.sort(np.degrees(np.arctan2(sides[:, 2], sides[:, 1])) % 360)
        np.testing.assert_allclose(np.diff(angles), 360 / N_TILT_AZIMUTHS, atol=1e-6)
    np.testing.assert_allclose([np.linalg.norm(a) for a in axes], 1.0)
    # the rolls: the coarse four first, then the rest of the half turn in 22.5 degree steps
    assert np.degrees(ROLLS_RAD[:4]).round(6).tolist() == [0, 90, 45, 135]
    assert sorted(np.degrees(ROLLS_RAD).round(6).tolist()) == [22.5 * k for k in range(8)]


def test_approach_axis_follows_a_pose_that_faces_the_robot_else_the_ray():
    import numpy as np

    from fruitloc.sim._trials import approach_axis

    camera = np.zeros(3)
    centre = np.array([0.6, 0.0, 0.0])
    facing = np.array([-0.8, 0.0, -0.6])       # calyx toward the camera and down
    axis, source = approach_axis(centre, facing, camera)
    assert source == "pose"
    np.testing.assert_allclose(axis, -facing)
    axis, source = approach_axis(centre, np.array([0.0, 1.0, 0.0]), camera)  # sideways
    assert source == "ray"
    np.testing.assert_allclose(axis, [1.0, 0.0, 0.0])
    assert approach_axis(centre, None, camera)[1] == "ray"


def test_cli_choices_are_the_enums_values():
    # the parser lists them by hand (building it must not import fruitloc.sim)
    from fruitloc.cli import build_parser
    from fruitloc.sim import Mix, Planner

    sub = next(a for a in build_parser()._actions if a.dest == "command").choices["simulate"]
    picking = next(a for a in sub._actions if a.dest == "action").choices["picking"]
    choices = {a.dest: set(a.choices) for a in picking._actions if a.choices}
    assert choices["mix"] == {m.value for m in Mix}
    assert choices["planner"] == {p.value for p in Planner}
    assert max(choices["looks"]) == MAX_LOOKS and min(choices["looks"]) == 1
    defaults = {a.dest: a.default for a in picking._actions}
    assert defaults["looks"] == TrialOptions().looks


@pytest.fixture(scope="module")
def small_trial():
    setup = prepare_trial(0, 1, "severe", image_wh=(320, 240))
    assert setup is not None
    return setup


def test_a_later_look_slides_the_camera_and_renders_the_same_tree(small_trial):
    import numpy as np

    T0, first = look_from(small_trial, 0)
    assert first is small_trial.render
    np.testing.assert_allclose(T0, BASE_FROM_CAMERA)
    for look, offset in enumerate(LOOK_OFFSETS_M, start=1):
        T, render = look_from(small_trial, look)
        np.testing.assert_allclose(T[:3, :3], T0[:3, :3])
        np.testing.assert_allclose(T[:3, 3] - T0[:3, 3], offset)
        # every apple's true centre, seen from the slid camera, is the same point in the base
        for a, truth in zip(small_trial.scene.apples, render.truth["apples"]):
            np.testing.assert_allclose(T[:3, :3] @ truth["center_m"] + T[:3, 3],
                                       T0[:3, :3] @ a.center_m + T0[:3, 3], atol=1e-9)
        assert not np.array_equal(render.left, first.left)
    # deterministic: rendered again (not from the cache), the same pixels
    from fruitloc.sim._trials import _render_look

    once = look_from(small_trial, 1)[1].left.copy()
    _render_look.cache_clear()
    np.testing.assert_array_equal(look_from(small_trial, 1)[1].left, once)
    with pytest.raises(InputError, match="look"):
        look_from(small_trial, MAX_LOOKS)


@pytest.mark.parametrize("looks", [0, MAX_LOOKS + 1, True, 2.0])
def test_trial_options_refuse_a_bad_number_of_looks(looks):
    with pytest.raises(InputError, match="looks"):
        TrialOptions(looks=looks)


class _SeesOnLook:
    """A locator that finds nothing until look ``look``, then the target where it truly is."""

    def __init__(self, setup, look: int) -> None:
        from fruitloc.sim import target_in_look

        self.render = look_from(setup, look)[1]
        self.centre_m = target_in_look(setup, look)
        self.diameter_m = 2 * setup.scene.apples[setup.target_id].radius_m
        self.calls = 0

    def locate(self, left, right):
        import numpy as np

        self.calls += 1
        seen = np.array_equal(left, self.render.left)
        fruits = [SimpleNamespace(position_m=self.centre_m, diameter_m=self.diameter_m,
                                  pose=None)] if seen else []
        return SimpleNamespace(fruits=fruits)


def test_the_robot_looks_again_at_a_target_it_has_not_found(small_trial):
    with PickingWorld() as world:
        once = run_trial(world, _SeesOnLook(small_trial, 2), small_trial, TrialOptions(looks=2))
        locator = _SeesOnLook(small_trial, 2)
        thrice = run_trial(world, locator, small_trial, TrialOptions(looks=MAX_LOOKS))
    assert once["failure"] == "not_found" and once["looks"] == 2
    assert "2 look(s)" in once["detail"]
    # found on the third look, it stops looking; whatever the grasp's fate, it was found
    assert thrice["looks"] == 3 and locator.calls == 3
    assert thrice["failure"] != "not_found" and thrice["located_error_mm"] == 0.0
    assert summarize([once, thrice])["found_on_later_look"] == 1


def test_target_in_look_is_the_target_seen_from_that_look(small_trial):
    import numpy as np

    from fruitloc.sim import target_in_look

    apple = small_trial.scene.apples[small_trial.target_id]
    np.testing.assert_allclose(target_in_look(small_trial, 0), apple.center_m, atol=1e-12)
    for look in range(1, MAX_LOOKS):
        render = look_from(small_trial, look)[1]
        np.testing.assert_allclose(target_in_look(small_trial, look),
                                   render.truth["apples"][small_trial.target_id]["center_m"],
                                   atol=1e-9)


def test_annotate_writes_a_picture_per_trial_with_the_target_marked(tmp_path):
    import cv2
    import numpy as np

    out = tmp_path / "run"
    assert main([*ARGS[:3], "1", "--seed", "0", "--mix", "uniform", "--segmenter", "color",
                 "--image-size", "320x240", "--annotate", "--out", str(out)]) == 0
    pictures = sorted((out / "pictures").glob("*.jpg"))
    assert [p.name for p in pictures] == ["trial_000.jpg"]
    image = cv2.imread(str(pictures[0]))
    assert image.shape == (240, 640, 3)
    row = json.loads((out / "trials.jsonl").read_text().splitlines()[0])
    # the target's outline: green for a pick, magenta for a failure, somewhere in the left half
    b, g, r = (image[:, :320, k].astype(int) for k in range(3))
    marked = ((g > 180) & (r < 80) & (b < 80)) if row["outcome"] == "success" else (
        (r > 180) & (b > 180) & (g < 80))
    assert np.count_nonzero(marked) > 20

