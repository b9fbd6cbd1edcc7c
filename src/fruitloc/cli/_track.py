"""``fruitloc track``: apples tracked across the frames of a sequence (:mod:`fruitloc.tracking`),
and, where the sequence has its truth (``fruitloc synth sequence``), how well."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fruitloc.cli._common import stereo_config, stereo_options


def add_parser(sub) -> None:
    p = sub.add_parser("track", help="persistent apple ids across a sequence of stereo pairs "
                       "with the camera's pose per frame",
                       description="Locate the apples of each frame folder of --frames (sorted; "
                       "each with left, right and rig.yaml, as fruitloc synth writes), move "
                       "them into the base frame with the frame's pose from --poses, and track "
                       "them (persistent ids, covariance fusion). Writes --out (JSON): the "
                       "tracks and each frame's apples with their track id; with the "
                       "sequence's truth_base.json, the tracking's errors too.")
    p.add_argument("--frames", type=Path, required=True, help="folder of frame folders")
    p.add_argument("--poses", type=Path, help="base_from_camera per frame (YAML/JSON poses: "
                   "[...] or CSV x,y,z,qx,qy,qz,qw; default: FRAMES/poses.yaml)")
    p.add_argument("--out", type=Path, required=True, help="result JSON")
    stereo_options(p)


def sequence_metrics(frames: list[dict], tracks: list[dict], truth: list[dict]) -> dict:
    """Id switches (a true apple's track id changing between its consecutive observations),
    fragmentations (a true apple's track ids beyond the first), and the fused centre error
    (each track against the true apple most of its observations belong to) by the number of
    views, against the single-frame error (frames' apples are paired with the truth by the
    nearest centre within 30 mm, in the base frame); false tracks are those with no
    observation within 30 mm of a true apple (a leaf or branch tracked as an apple)."""
    import numpy as np

    centres = np.array([a["center_m"] for a in truth]).reshape(-1, 3)
    seen: dict[int, list[int]] = {}
    votes: dict[int, dict[int, int]] = {}
    single = []
    for frame in frames:
        for f in frame["fruits"]:
            if f["track_id"] is None or not len(centres):
                continue
            d = np.linalg.norm(centres - f["position_base_m"], axis=1)
            k = int(np.argmin(d))
            if d[k] > 0.03:
                continue
            single.append(float(d[k]))
            seen.setdefault(k, []).append(f["track_id"])
            votes.setdefault(f["track_id"], {}).setdefault(k, 0)
            votes[f["track_id"]][k] += 1
    switches = sum(int(np.sum(np.diff(ids) != 0)) for ids in seen.values())
    fragments = sum(len(set(ids)) - 1 for ids in seen.values())
    by_views: dict[int, list[float]] = {}
    for t in tracks:
        if t["id"] not in votes:
            continue
        k = max(votes[t["id"]], key=votes[t["id"]].get)
        by_views.setdefault(t["n_views"], []).append(
            float(np.linalg.norm(centres[k] - t["position_base_m"])))
    return {"true_apples_seen": len(seen), "tracks": len(tracks), "id_switches": switches,
            "fragmentations": fragments,
            "false_tracks": sum(t["id"] not in votes for t in tracks),
            "single_frame_error_mm": {"median": float(np.median(single) * 1e3) if single else None,
                                      "n": len(single)},
            "fused_error_mm_by_views": {str(n): {"median": float(np.median(v) * 1e3),
                                                 "n": len(v)}
                                        for n, v in sorted(by_views.items())}}


def run(args: argparse.Namespace) -> int:
    import json

    from fruitloc._io import write_json
    from fruitloc._pairs import find_pairs
    from fruitloc._readers import read_image
    from fruitloc.camera import load_rig
    from fruitloc.camera._handeye import read_robot_poses
    from fruitloc.errors import FruitlocError, InputError
    from fruitloc.pipeline import StereoLocator
    from fruitloc.schema import fruit_to_json
    from fruitloc.tracking import AppleTracker

    pairs = [p for p in find_pairs(args.frames) if p[3] is not None]
    if not pairs:
        raise InputError(f"expected frame folders with left, right and rig.yaml in "
                         f"{args.frames}, got none")
    poses = read_robot_poses(args.poses or args.frames / "poses.yaml")
    if len(poses) != len(pairs):
        raise InputError(f"expected one pose per frame, got {len(poses)} poses and "
                         f"{len(pairs)} frames")
    config = stereo_config(args)
    locator, tracker, frames = StereoLocator(load_rig(pairs[0][3]), config), AppleTracker(), []
    skipped = []
    for (name, left, right, _rig), pose in zip(pairs, poses):
        try:
            result = locator.locate(read_image(left), read_image(right))
        except FruitlocError as exc:    # one bad frame: reported, the others still tracked
            print(f"fruitloc track: skipped frame {name}: {exc}", file=sys.stderr, flush=True)
            skipped.append({"name": name, "error": str(exc)})
            continue
        tracked = tracker.update(pose, result.fruits)
        fruits = []
        for fruit, track in zip(result.fruits, tracked):
            doc = fruit_to_json(fruit)
            doc["position_base_m"] = [float(v) for v in pose[:3, :3] @ fruit.position_m
                                      + pose[:3, 3]]
            doc["track_id"] = None if track is None else track.id
            fruits.append(doc)
        frames.append({"name": name, "fruits": fruits})
    tracks = [t.to_json() for t in tracker.tracks]
    if not frames:
        raise InputError(f"expected at least one readable frame in {args.frames}, got "
                         f"{len(skipped)} skipped (first: {skipped[0]['error']})")
    out = {"frames": frames, "tracks": tracks, "skipped": skipped}
    truth_file = args.frames / "truth_base.json"
    if truth_file.is_file():
        out["evaluation"] = sequence_metrics(frames, tracks,
                                             json.loads(truth_file.read_text())["apples"])
    write_json(args.out, out)
    line = f"{len(tracks)} apples tracked over {len(frames)} frames"
    if "evaluation" in out:
        e = out["evaluation"]
        line += (f" ({e['true_apples_seen']} true apples seen; {e['id_switches']} id switches, "
                 f"{e['fragmentations']} fragmentations, {e['false_tracks']} false tracks)")
    if skipped:
        line += f"; {len(skipped)} frames skipped (listed under 'skipped')"
    print(f"{line}; wrote {args.out}", file=sys.stdout)
    return 0
