"""Issue 17: batches (``locate --pairs``, ``segment DIR``) finish whatever their items are, and
``summary.json`` records every item's outcome: bad items of each kind among good ones, name
collisions, stale outputs, ``--resume``, interrupts (Ctrl-C in process, SIGTERM to a real
process) and the atomic writer's temporary files."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from fruitloc.cli import main
from scene_helpers import small_scene


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return small_scene(tmp_path_factory.mktemp("scene"), rectified=True)


def _pair(folder: Path, scene: Path, name: str) -> Path:
    """A pair sub-folder NAME/ (left.png, right.png, rig.yaml) copied from the scene."""
    target = folder / name
    target.mkdir(parents=True)
    for f in ("left.png", "right.png", "rig.yaml"):
        shutil.copy(scene / f, target / f)
    return target


def _summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def _outcomes(summary: dict, key: str = "pair") -> dict[str, str]:
    return {item[key]: item["outcome"] for item in summary["items"]}


def _hidden(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


# ----------------------------------------------------------------------------- locate
@pytest.fixture
def bad_pairs(tmp_path, scene):
    """Good pairs first and last, one bad pair of each kind between them."""
    pairs = tmp_path / "pairs"
    _pair(pairs, scene, "a_good")
    (_pair(pairs, scene, "b_empty") / "left.png").write_bytes(b"")
    data = (scene / "left.png").read_bytes()
    (_pair(pairs, scene, "c_truncated") / "left.png").write_bytes(data[: len(data) // 3])
    (_pair(pairs, scene, "d_noise") / "right.png").write_bytes(os.urandom(3000))
    (_pair(pairs, scene, "e_no_right") / "right.png").unlink()
    rig = _pair(pairs, scene, "f_rig_list") / "rig.yaml"
    rig.write_text(rig.read_text().replace("K1: !!opencv-matrix", "K1: [1, 2, 3]\nK0: !!opencv-matrix"))
    (_pair(pairs, scene, "g_rig_mm") / "rig.yaml").write_text(
        "%YAML:1.0\nimage_width: 320\nimage_height: 240\nfx: 320\ncx: 160\ncy: 120\n"
        "baseline_m: 60\n")
    grey = _pair(pairs, scene, "h_grey")
    for side in ("left", "right"):
        cv2.imwrite(str(grey / f"{side}.png"),
                    cv2.imread(str(scene / f"{side}.png"), cv2.IMREAD_GRAYSCALE))
    _pair(pairs, scene, "i_twice")
    for side in ("left", "right"):  # i_twice/ beside i_twice_left.png: both would be i_twice.json
        shutil.copy(scene / f"{side}.png", pairs / f"i_twice_{side}.png")
    _pair(pairs, scene, "z_good")
    return pairs


def test_locate_batch_with_a_bad_pair_of_each_kind(bad_pairs, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["locate", "--pairs", str(bad_pairs), "--out", str(out), "--rig",
                 str(bad_pairs / "a_good" / "rig.yaml")]) == 0
    err = capsys.readouterr().err
    assert "Traceback" not in err
    summary = _summary(out)
    assert _outcomes(summary) == {
        "a_good": "located", "b_empty": "failed", "c_truncated": "failed", "d_noise": "failed",
        "e_no_right": "failed", "f_rig_list": "failed", "g_rig_mm": "failed",
        "h_grey": "located", "i_twice": "failed", "z_good": "located"}
    assert [i["outcome"] for i in summary["items"]].count("failed") == 8  # i_twice twice
    assert (summary["pairs"], summary["located"], summary["failed"]) == (11, 3, 8)
    assert summary["not_run"] == 0 and summary["interrupted"] is False
    errors = {i["pair"]: i.get("error", "") for i in summary["items"]}
    assert "empty file" in errors["b_empty"] and "truncated" in errors["c_truncated"]
    assert "unreadable" in errors["d_noise"] and "no file" in errors["e_no_right"]
    assert "!!opencv-matrix" in errors["f_rig_list"] and "millimetres" in errors["g_rig_mm"]
    assert "one input per output name" in errors["i_twice"]
    grey = next(i for i in summary["items"] if i["pair"] == "h_grey")
    assert any("greyscale" in w for w in grey["warnings"])
    for line in err.strip().splitlines():  # one line per skipped pair or warning
        assert line.startswith(("fruitloc: skipped ", "fruitloc: warning: ")), line
    assert sorted(p.name for p in out.iterdir()) == ["a_good.json", "h_grey.json",
                                                    "summary.json", "z_good.json"]
    assert summary["fruits"] == sum(len(json.loads((out / f"{n}.json").read_text())["fruits"])
                                    for n in ("a_good", "h_grey", "z_good"))


def test_name_collisions_fail_instead_of_overwriting(scene, tmp_path, capsys):
    pairs = tmp_path / "pairs"
    pairs.mkdir()
    for ext in (".png", ".jpg"):  # a_left.png + a_left.jpg: both a.json
        for side in ("left", "right"):
            cv2.imwrite(str(pairs / f"a_{side}{ext}"), cv2.imread(str(scene / f"{side}.png")))
    _pair(pairs, scene, "summary")  # would overwrite summary.json
    _pair(pairs, scene, "b")
    out = tmp_path / "out"
    assert main(["locate", "--pairs", str(pairs), "--out", str(out), "--rig",
                 str(scene / "rig.yaml")]) == 0
    summary = _summary(out)
    assert [(i["pair"], i["outcome"]) for i in summary["items"]] == [
        ("a", "failed"), ("a", "failed"), ("b", "located"), ("summary", "failed")]
    assert "a_left.jpg" in summary["items"][0]["error"]
    assert "a_left.png" in summary["items"][0]["error"]
    assert "summary.json" in summary["items"][3]["error"]
    assert not (out / "a.json").exists() and (out / "b.json").is_file()


def test_stale_output_of_a_pair_that_now_fails_is_removed(scene, tmp_path, capsys):
    pairs = tmp_path / "pairs"
    for name in ("p0", "p1", "p2"):
        _pair(pairs, scene, name)
    out = tmp_path / "out"
    args = ["locate", "--pairs", str(pairs), "--out", str(out), "--annotate"]
    assert main(args) == 0 and (out / "p1.json").is_file() and (out / "p1.png").is_file()
    (pairs / "p1" / "left.png").write_bytes(b"")
    assert main(args) == 0
    summary = _summary(out)
    p1 = next(i for i in summary["items"] if i["pair"] == "p1")
    assert p1["outcome"] == "failed"
    assert sorted(Path(p).name for p in p1["removed_stale"]) == ["p1.json", "p1.png"]
    assert not (out / "p1.json").exists() and not (out / "p1.png").exists()
    assert (out / "p0.json").is_file() and (out / "p2.png").is_file()


def test_resume_skips_complete_and_newer_outputs(scene, tmp_path, capsys):
    pairs = tmp_path / "pairs"
    for name in ("p0", "p1", "p2"):
        _pair(pairs, scene, name)
    out = tmp_path / "out"
    args = ["locate", "--pairs", str(pairs), "--out", str(out), "--annotate", "--resume"]
    assert main(args) == 0
    assert _summary(out)["located"] == 3
    first = {n: (out / f"{n}.json").stat().st_mtime_ns for n in ("p0", "p1", "p2")}
    # p1's image is newer than its result; p2's picture is missing: both are done again
    future = time.time() + 5
    os.utime(pairs / "p1" / "left.png", (future, future))
    (out / "p2.png").unlink()
    capsys.readouterr()
    assert main(args) == 0
    summary = _summary(out)
    assert _outcomes(summary) == {"p0": "skipped-resumed", "p1": "located", "p2": "located"}
    assert (summary["located"], summary["resumed"], summary["failed"]) == (2, 1, 0)
    assert summary["fruits"] == sum(i["fruits"] for i in summary["items"])
    assert (out / "p0.json").stat().st_mtime_ns == first["p0"]
    assert "1 resumed" in capsys.readouterr().out
    # other options: nothing is resumed
    assert main(args + ["--points", "four"]) == 0
    assert _summary(out)["resumed"] == 0
    assert "points changed" in capsys.readouterr().err


def test_interrupt_writes_the_summary_and_leaves_no_temporary_file(scene, tmp_path,
                                                                   monkeypatch, capsys):
    import fruitloc.cli._locate as cli

    pairs = tmp_path / "pairs"
    for name in ("p0", "p1", "p2", "p3"):
        _pair(pairs, scene, name)
    out = tmp_path / "out"
    real = cli._locate_one

    def interrupted_on_p2(locator, config, left, right, json_out, annotate, *rest):
        if left.parent.name == "p2":
            from fruitloc._io import write_atomic

            def ctrl_c(tmp):  # Ctrl-C while the result is being written
                Path(tmp).write_text("{")
                raise KeyboardInterrupt

            write_atomic(json_out, ctrl_c)
        return real(locator, config, left, right, json_out, annotate, *rest)

    monkeypatch.setattr(cli, "_locate_one", interrupted_on_p2)
    assert main(["locate", "--pairs", str(pairs), "--out", str(out)]) == 130
    assert "interrupted" in capsys.readouterr().err
    summary = _summary(out)
    assert summary["interrupted"] is True
    assert _outcomes(summary) == {"p0": "located", "p1": "located", "p2": "not-run",
                                  "p3": "not-run"}
    assert summary["not_run"] == 2 and _hidden(out) == []
    assert not (out / "p2.json").exists()


def test_an_interrupt_inside_compiled_code_still_stops_the_batch(scene, tmp_path, monkeypatch,
                                                                 capsys):
    """A signal raised inside numba's dispatcher comes out as a SystemError whose cause is
    the interrupt: the batch stops as after Ctrl-C, it does not record a bug and go on."""
    import fruitloc.cli._locate as cli

    pairs = tmp_path / "pairs"
    for name in ("p0", "p1", "p2"):
        _pair(pairs, scene, name)
    real = cli._locate_one

    def interrupted_in_numba_on_p1(locator, config, left, right, json_out, annotate, *rest):
        if left.parent.name == "p1":
            try:
                raise KeyboardInterrupt
            except KeyboardInterrupt as exc:
                raise SystemError("returned a result with an exception set") from exc
        return real(locator, config, left, right, json_out, annotate, *rest)

    monkeypatch.setattr(cli, "_locate_one", interrupted_in_numba_on_p1)
    out = tmp_path / "out"
    assert main(["locate", "--pairs", str(pairs), "--out", str(out)]) == 130
    summary = _summary(out)
    assert summary["interrupted"] is True
    assert _outcomes(summary) == {"p0": "located", "p1": "not-run", "p2": "not-run"}


def test_a_bug_on_one_item_does_not_stop_the_batch(scene, tmp_path, monkeypatch, capsys):
    import fruitloc.cli._locate as cli

    pairs = tmp_path / "pairs"
    for name in ("p0", "p1", "p2"):
        _pair(pairs, scene, name)
    real = cli._locate_one

    def buggy_on_p1(locator, config, left, right, json_out, annotate, *rest):
        if left.parent.name == "p1":
            raise TypeError("a bug")
        return real(locator, config, left, right, json_out, annotate, *rest)

    monkeypatch.setattr(cli, "_locate_one", buggy_on_p1)
    out = tmp_path / "out"
    assert main(["locate", "--pairs", str(pairs), "--out", str(out)]) == 0
    summary = _summary(out)
    assert _outcomes(summary) == {"p0": "located", "p1": "failed", "p2": "located"}
    assert "internal error" in summary["failures"][0]["error"]
    assert "TypeError: a bug" in capsys.readouterr().err


def test_sigterm_writes_the_summary_and_a_rerun_cleans_temporary_files(scene, tmp_path):
    pairs = tmp_path / "pairs"
    for k in range(40):
        _pair(pairs, scene, f"p{k:02d}")
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "fruitloc", "locate", "--pairs", str(pairs), "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while not (out / "p01.json").exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert "fruitloc: terminated" in err and "Traceback" not in err
    summary = _summary(out)
    assert summary["interrupted"] is True and len(summary["items"]) == 40
    assert summary["not_run"] > 0 and summary["located"] >= 2
    assert summary["located"] + summary["not_run"] == 40
    assert _hidden(out) == []
    # what a SIGKILLed run leaves (this version's and earlier versions' names) goes on a re-run
    (out / ".p05.json.fruitloc-tmp.abcd1234.json").write_bytes(b"")
    (out / ".p06.json.k2j3h4k5.json").write_bytes(b"")
    (out / ".notes").write_text("the user's own hidden file stays")
    done = subprocess.run(cmd + ["--resume"], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    summary = _summary(out)
    assert summary["removed_temp_files"] == 2 and _hidden(out) == [".notes"]
    assert summary["resumed"] >= 2 and summary["resumed"] + summary["located"] == 40


# ----------------------------------------------------------------------------- segment
def test_segment_batch_with_a_bad_image_of_each_kind(scene, tmp_path, capsys):
    images = tmp_path / "images"
    images.mkdir()
    good = cv2.imread(str(scene / "left.png"))
    cv2.imwrite(str(images / "a_good.png"), good)
    (images / "b_empty.png").write_bytes(b"")
    data = (scene / "left.png").read_bytes()
    (images / "c_truncated.png").write_bytes(data[: len(data) // 2])
    (images / "d_noise.jpg").write_bytes(os.urandom(2000))
    (images / "e_dir.png").mkdir()  # a folder named like an image is not an image
    cv2.imwrite(str(images / "f_twice.png"), good)
    cv2.imwrite(str(images / "f_twice.jpg"), good)
    cv2.imwrite(str(images / "g_grey.png"), cv2.cvtColor(good, cv2.COLOR_BGR2GRAY))
    (images / "h_tail.png").write_bytes(data + b"bytes after IEND")
    cv2.imwrite(str(images / "z_good.png"), good)
    out = tmp_path / "out"
    assert main(["segment", "--image", str(images), "--out", str(out), "--annotate",
                 "--segmenter", "color"]) == 0
    err = capsys.readouterr().err
    assert "Traceback" not in err
    summary = _summary(out)
    outcomes = [(Path(i["image"]).name, i["outcome"]) for i in summary["items"]]
    assert outcomes == [("a_good.png", "segmented"), ("b_empty.png", "failed"),
                        ("c_truncated.png", "failed"), ("d_noise.jpg", "failed"),
                        ("f_twice.jpg", "failed"), ("f_twice.png", "failed"),
                        ("g_grey.png", "segmented"), ("h_tail.png", "segmented"),
                        ("z_good.png", "segmented")]
    assert (summary["images"], summary["segmented"], summary["failed"]) == (9, 4, 5)
    assert summary["segmenter"] == "color" and len(summary["failures"]) == 5
    assert any("greyscale" in w for w in summary["items"][6]["warnings"])
    assert "f_twice.json" in summary["items"][4]["error"]
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [f"{n}.{e}" for n in ("a_good", "g_grey", "h_tail", "z_good") for e in ("json", "png")]
        + ["summary.json"])
    assert summary["instances"] == sum(i.get("instances", 0) for i in summary["items"])


def test_segment_resume(scene, tmp_path, capsys):
    images = tmp_path / "images"
    images.mkdir()
    for name in ("a", "b"):
        shutil.copy(scene / "left.png", images / f"{name}.png")
    out = tmp_path / "out"
    args = ["segment", "--image", str(images), "--out", str(out), "--resume"]
    assert main(args) == 0
    future = time.time() + 5
    os.utime(images / "b.png", (future, future))
    assert main(args) == 0
    summary = _summary(out)
    assert [i["outcome"] for i in summary["items"]] == ["skipped-resumed", "segmented"]
    assert summary["resumed"] == 1 and summary["segmented"] == 1
    assert summary["instances"] == 2 * len(json.loads((out / "b.json").read_text())["instances"])
    # a resumed item's result must match the options: another segmenter redoes it
    assert main(args + ["--segmenter", "hue"]) == 0
    assert _summary(out)["resumed"] == 0


def test_segment_into_its_own_folder_never_overwrites_an_input(scene, tmp_path, capsys):
    images = tmp_path / "images"
    images.mkdir()
    shutil.copy(scene / "left.png", images / "a.png")
    before = (images / "a.png").read_bytes()
    assert main(["segment", "--image", str(images), "--out", str(images), "--annotate"]) == 1
    summary = _summary(images)
    assert summary["failed"] == 1 and "an input" in summary["failures"][0]["error"]
    assert (images / "a.png").read_bytes() == before
    assert np.array_equal(cv2.imread(str(images / "a.png")), cv2.imread(str(scene / "left.png")))
