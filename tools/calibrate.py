"""Calibrate a stereo pair from board images and write the calibration YAML of the conventions.

    python -m tools.calibrate --board chessboard --cols 9 --rows 6 --square 0.025 \\
        --left 'left*.jpg' --right 'right*.jpg' --out calib.yaml [--floor-left IMG --floor-right IMG]
    python -m tools.calibrate --board charuco --dict DICT_6X6_250 --squares-x 5 --squares-y 7 \\
        --square 0.04 --marker 0.02 --left 'cam0/*.png' --right 'cam1/*.png' --out calib.yaml

Left and right images pair by the part of their names the wildcards match (left01.jpg with
right01.jpg). The tool finds the board in every pair, calibrates both cameras and the pair, drops
views whose reprojection RMS is far off and calibrates again, prints the RMS per view and overall,
names every pair it dropped and why, and places the world from a board lying on the floor when
one pair of it is given. A thin layer over motion.capture.markers (boards) and motion.capture.stereo.

Calibrations from other tools (Qualisys QTM .qca.txt XML, Pose2Sim / Anipose TOML) and back:

    python -m tools.calibrate import --from qualisys Calib.qca.txt --cameras cam01,cam02 --out calib.yaml \\
        [--image-size cam01=1080x1920 ... | --video cam01=cam01.mp4 ...] [--crop topleft|centre|bottomright]
    python -m tools.calibrate import --from pose2sim Calib.toml [--cameras ...] --out calib.yaml
    python -m tools.calibrate import --to pose2sim calib.yaml --out Calib.toml

Two or more cameras calibrated from a take of a person, no board (motion.capture.self_calibration):

    python -m tools.calibrate person --video cam01=A.mp4 --video cam02=B.mp4 (--baseline M | --height M) \
        [--fov DEG | --focal-px F | --focal-px CAM=F ...] [--same-cameras] [--sync sync.json] --out calib.yaml

(without --fov and --focal-px the focal lengths are estimated when the person's distance from the
cameras varies enough over the take, motion.capture.self_calibration.FOCAL_DEPTH_RATIO; --height is
the person's height to the top of the head, measured in the take from MediaPipe's person mask where
they stand or walk upright, motion.capture.self_calibration.stature_from_silhouette; a take where they
never do, knees bent or bowing throughout, is refused: give --baseline, self_calibration.posture)

A calibration of three or more cameras, refined from a take of a person filmed by them all:

    python -m tools.calibrate refine calib.yaml --video cam01=cam01.mp4 --video cam02=cam02.mp4 \
        --video cam03=cam03.mp4 [--frames 300] --out refined.yaml

MediaPipe finds the person's keypoints in every video (motion.capture.pose), left and right are fixed over
the take (motion.capture.pose.left_right_of_views), and each camera's principal point is moved
by the constant image offset that makes the views agree (motion.capture.multiview.refine_principal_points):
what a camera knocked since its calibration, or a sensor window not quite the one assumed, leaves.
Any pair of the refined cameras is then used as usual (`triangulate.cameras=[cam01, cam02]`).

The world becomes the conventions' (+Y up = the lab's +Z, floor Y = 0; motion.capture.calibration_formats).
Without --cameras every camera of the file is kept (in file order); with two or more the YAML
holds them all (camera_count, camera_names, K3 …), the first two as the stereo pair. --image-size
gives the size of a camera's images; one that differs from the calibrated size is an error unless
--crop says which window of the sensor the images are (motion.capture.multiview.CameraGroup.fit_to_images).
--video NAME=FILE takes a camera's image size from its video and checks the file written against
it (a calibration that does not fit the video would stop the video graph at its first frame).
An imported calibration has no measured reprojection RMS (its `rms` is 0: unknown).
"""
from __future__ import annotations

import argparse
import glob
import re
import sys
from pathlib import Path

import cv2
import numpy as np

from motion.capture.markers import BoardNotFound, ChessboardTarget, CharucoTarget, match_board_views
from motion.capture.multiview import CalibrationError
from motion.capture.stereo import calibrate_stereo, world_from_floor_board


class ToolError(Exception):
    """A problem with the tool's inputs, reported as one line."""


def _glob_regex(pattern: str) -> re.Pattern:
    """The glob as a regex whose groups are what each wildcard matched."""
    out, i = [], 0
    while i < len(pattern):
        ch = pattern[i]
        if pattern.startswith("**", i):
            out.append("(.*)")
            i += 2
        elif ch == "*":
            out.append("([^/]*)")
            i += 1
        elif ch == "?":
            out.append("([^/])")
            i += 1
        elif ch == "[":
            j = pattern.find("]", i + 1)
            if j < 0:
                out.append(re.escape(ch))
                i += 1
            else:
                body = pattern[i + 1:j].replace("\\", "\\\\")
                if body.startswith("!"):
                    body = "^" + body[1:]
                out.append(f"([{body}])")
                i = j + 1
        else:
            out.append(re.escape(ch))
            i += 1
    return re.compile("".join(out) + r"\Z")


def pair_images(left_glob: str, right_glob: str) -> tuple[list[tuple[str, str]], list[str]]:
    """Pairs (left, right) matched by their wildcard parts, and notes on files left unpaired."""
    lefts = sorted(glob.glob(left_glob, recursive=True))
    rights = sorted(glob.glob(right_glob, recursive=True))
    if not lefts:
        raise ToolError(f"--left {left_glob!r} matches no file")
    if not rights:
        raise ToolError(f"--right {right_glob!r} matches no file")
    rl, rr = _glob_regex(left_glob), _glob_regex(right_glob)
    key_l = {m.groups(): p for p in lefts if (m := rl.match(p))}
    key_r = {m.groups(): p for p in rights if (m := rr.match(p))}
    common = sorted(set(key_l) & set(key_r))
    notes = []
    if common:
        pairs = [(key_l[k], key_r[k]) for k in common]
        notes += [f"{key_l[k]}: no right image with the same name part" for k in sorted(set(key_l) - set(key_r))]
        notes += [f"{key_r[k]}: no left image with the same name part" for k in sorted(set(key_r) - set(key_l))]
    elif len(lefts) == len(rights):
        pairs = list(zip(lefts, rights))
        notes.append("left and right names share no wildcard part: paired in sorted order")
    else:
        raise ToolError(f"cannot pair {len(lefts)} left with {len(rights)} right images (no common name parts)")
    return pairs, notes


def _make_board(args) -> ChessboardTarget | CharucoTarget:
    if args.board == "chessboard":
        if args.cols is None or args.rows is None:
            raise ToolError("--board chessboard needs --cols and --rows (inner corners)")
        return ChessboardTarget(args.cols, args.rows, args.square)
    if args.squares_x is None or args.squares_y is None or args.marker is None:
        raise ToolError("--board charuco needs --squares-x, --squares-y and --marker")
    return CharucoTarget(args.squares_x, args.squares_y, args.square, args.marker, args.dict, args.legacy)


def _read(path: str) -> np.ndarray:
    img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise BoardNotFound(f"cannot read {path} as an image")
    return img


def collect_views(board, pairs, min_points: int = 6):
    """Detect the board in every pair -> (views [(name, obj, L, R)], dropped [(name, reason)], image size)."""
    views, dropped, size = [], [], None
    for left, right in pairs:
        name = f"{Path(left).name} + {Path(right).name}"
        try:
            a, b = _read(left), _read(right)
            if a.shape != b.shape:
                raise BoardNotFound(f"left is {a.shape[1]}x{a.shape[0]} but right is {b.shape[1]}x{b.shape[0]} px")
            here = (a.shape[1], a.shape[0])
            if size is None:
                size = here
            elif here != size:
                raise BoardNotFound(f"images are {here[0]}x{here[1]} px, the first pair's are {size[0]}x{size[1]}")
            obj, L, R = match_board_views(board.detect(a), board.detect(b), min_points)
        except BoardNotFound as exc:
            dropped.append((name, str(exc)))
            continue
        views.append((name, obj, L, R))
    return views, dropped, size


def run(args) -> int:
    if bool(args.floor_left) != bool(args.floor_right):
        raise ToolError("--floor-left and --floor-right go together")
    board = _make_board(args)
    pairs, notes = pair_images(args.left, args.right)
    for n in notes:
        print(f"note: {n}")
    views, dropped, size = collect_views(board, pairs)
    if len(views) < 3:
        for name, why in dropped:
            print(f"dropped {name}: {why}")
        raise ToolError(f"only {len(views)} usable pairs of {len(pairs)} (need at least 3)")

    def calibrate(vs):
        return calibrate_stereo([v[1] for v in vs], [v[2] for v in vs], [v[3] for v in vs], size,
                                refine_intrinsics=args.refine_intrinsics)

    calib, per_view, rms = calibrate(views)
    # Views far worse than the rest (a blurred or misdetected board) are dropped once.
    limit = max(args.max_view_rms, 3.0 * float(np.median(per_view.max(axis=1))))
    bad = per_view.max(axis=1) > limit
    if bad.any() and (~bad).sum() >= 3:
        for v, e in zip(np.array(views, dtype=object)[bad], per_view[bad]):
            dropped.append((v[0], f"reprojection RMS {e.max():.2f} px > {limit:.2f} px (left {e[0]:.2f}, right {e[1]:.2f})"))
        views = [v for v, b in zip(views, bad) if not b]
        calib, per_view, rms = calibrate(views)

    print(f"{len(views)} of {len(pairs)} pairs used, images {size[0]}x{size[1]} px")
    print(f"{'pair':<40} {'left px':>8} {'right px':>8}")
    for (name, *_), (el, er) in zip(views, per_view):
        print(f"{name:<40} {el:8.3f} {er:8.3f}")
    for name, why in dropped:
        print(f"dropped {name}: {why}")
    print(f"overall stereo RMS {rms:.3f} px")
    square = args.square
    left, right = calib.cameras
    print(f"baseline {calib.baseline():.4f} m = {calib.baseline() / square:.3f} squares; "
          f"T = {np.array2string(calib.relative_pose()[1], precision=4)}; fx left {left.K[0, 0]:.1f} px, "
          f"right {right.K[0, 0]:.1f} px")

    if args.floor_left:
        try:
            fa, fb = _read(args.floor_left), _read(args.floor_right)
            calib.check_image_size(fa.shape[1], fa.shape[0], f"floor image {args.floor_left}", camera=0)
            calib.check_image_size(fb.shape[1], fb.shape[0], f"floor image {args.floor_right}", camera=1)
            obj, L, R = match_board_views(board.detect(fa), board.detect(fb))
        except BoardNotFound as exc:
            raise ToolError(f"floor pair {args.floor_left} + {args.floor_right}: {exc}") from None
        R_world, t_world, residual = world_from_floor_board(calib, obj, L, R, forward=args.forward,
                                                            board_thickness=args.board_thickness)
        calib = calib.with_world(R_world, t_world)
        height = calib.centres()[:, 1]
        print(f"floor from the board: fit residual {residual * 1000:.1f} mm, cameras {height[0]:.3f} m "
              f"and {height[1]:.3f} m above the floor")
    else:
        print("note: no floor pair given: the world is provisional (left camera assumed level, origin at it); "
              "place it with --floor-left/--floor-right or from the feet (motion.capture.stereo.world_from_feet)")
    calib.save(args.out)
    print(f"wrote {args.out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m tools.calibrate", description=__doc__.split("\n\n")[0])
    p.add_argument("--board", choices=("chessboard", "charuco"), required=True)
    p.add_argument("--cols", type=int, help="chessboard inner corners along a row")
    p.add_argument("--rows", type=int, help="chessboard inner corners along a column")
    p.add_argument("--square", type=float, required=True, help="square size, metres")
    p.add_argument("--dict", default="DICT_6X6_250", help="ChArUco marker dictionary")
    p.add_argument("--squares-x", type=int, dest="squares_x")
    p.add_argument("--squares-y", type=int, dest="squares_y")
    p.add_argument("--marker", type=float, help="ChArUco marker size, metres")
    p.add_argument("--legacy", action="store_true", help="ChArUco board of OpenCV < 4.6 layout (even rows)")
    p.add_argument("--left", required=True, help="glob of the left images (quote it)")
    p.add_argument("--right", required=True, help="glob of the right images (quote it)")
    p.add_argument("--out", required=True, help="calibration YAML to write")
    p.add_argument("--floor-left", dest="floor_left", help="left image of a board lying on the floor")
    p.add_argument("--floor-right", dest="floor_right", help="right image of the same")
    p.add_argument("--forward", default="toward_camera",
                   help="world +Z from the floor board: toward_camera (default), away_from_camera, +x, -x, +y, -y")
    p.add_argument("--board-thickness", type=float, default=0.0, dest="board_thickness", help="metres")
    p.add_argument("--max-view-rms", type=float, default=1.0, dest="max_view_rms",
                   help="drop views above this RMS (px) or 3x the median, whichever is larger")
    p.add_argument("--refine-intrinsics", action="store_true", dest="refine_intrinsics",
                   help="refine both cameras' intrinsics in the stereo step (default: fixed)")
    return p


def _name_value(text: str, option: str, expected: str) -> tuple[str, str]:
    """`NAME=VALUE` of a repeatable option (both stripped, neither empty); else a ToolError saying `expected`."""
    name, sep, value = text.partition("=")
    if not sep or not name.strip() or not value.strip():
        raise ToolError(f"{option} {text!r}: expected {expected}")
    return name.strip(), value.strip()


def _parse_size(text: str) -> tuple[str, tuple[int, int]]:
    expected = "NAME=WIDTHxHEIGHT, e.g. cam01=1080x1920"
    name, size = _name_value(text, "--image-size", expected)
    w, x, h = size.lower().partition("x")
    if not x or not w.isdigit() or not h.isdigit():
        raise ToolError(f"--image-size {text!r}: expected {expected}")
    return name, (int(w), int(h))


def _video_sizes(items, names, sizes) -> dict:
    """--video NAME=FILE: {camera: (file, its frames' (width, height))}; errors name the option."""
    from media.recordings import video_size

    out = {}
    for item in items:
        name, video = _name_value(item, "--video", "CAMERA=VIDEO, e.g. cam01=cam01.mp4")
        if name not in names:
            raise ToolError(f"--video names {name}, not among the cameras {', '.join(names)}")
        try:
            size = video_size(video)
        except ValueError as e:
            raise ToolError(f"--video {name}={video}: {e}") from None
        if name in sizes and sizes[name] != size:
            raise ToolError(f"--video {name}={video} is {size[0]}x{size[1]} px but --image-size says "
                            f"{sizes[name][0]}x{sizes[name][1]}")
        out[name] = (video, size)
    return out


def run_import(args) -> int:
    from motion.capture.calibration_formats import format_pose2sim_toml, parse_pose2sim_toml, parse_qca
    from motion.capture.multiview import load_camera_group

    if (args.source_format is None) == (args.target_format is None):
        raise ToolError("import: give exactly one of --from (qualisys, pose2sim) or --to (pose2sim)")
    path = Path(args.file)
    if not path.is_file():
        raise ToolError(f"{path}: file not found")
    cameras = [c.strip() for c in args.cameras.split(",") if c.strip()] if args.cameras else None
    if cameras is not None and len(cameras) < 2:
        raise ToolError(f"--cameras {args.cameras!r}: name at least two cameras")
    if args.target_format:
        group = load_camera_group(path)
        if cameras:
            group = group.subset(cameras)
        Path(args.out).write_text(format_pose2sim_toml(group))
        print(f"{path}: {len(group)} cameras ({', '.join(group.names)}) written to {args.out} as Pose2Sim TOML "
              "(world turned to +Z up)")
        return 0
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise ToolError(f"{path}: not a text file") from None
    parse = parse_qca if args.source_format == "qualisys" else parse_pose2sim_toml
    group = parse(text, str(path), cameras)
    sizes = dict(_parse_size(s) for s in args.image_size)
    unknown = sorted(set(sizes) - set(group.names))
    if unknown:
        raise ToolError(f"--image-size names {', '.join(unknown)}, not among the cameras {', '.join(group.names)}")
    videos = _video_sizes(args.video, group.names, sizes)
    sizes.update({name: size for name, (_, size) in videos.items()})
    # the videos' sizes among them: what triangulate checks at the first frame, checked (or fitted) here
    group, notes = group.fit_to_images(sizes, crop=args.crop)
    for n in notes:
        print(f"note: {n}")
    group.save(args.out)
    for cam in group.cameras:
        c = cam.centre()
        print(f"{cam.name}: {cam.width}x{cam.height} px, f {cam.K[0, 0]:.1f} px, centre ({cam.K[0, 2]:.1f}, "
              f"{cam.K[1, 2]:.1f}) px, at ({c[0]:.3f}, {c[1]:.3f}, {c[2]:.3f}) m")
    print_written(args.out, group)
    return 0


def print_written(out: str, group) -> None:
    """The last line of a calibration written: the file, its cameras, the pair a graph takes."""
    print(f"wrote {out} ({len(group)} cameras; stereo pair {group.names[0]} + {group.names[1]})")


def build_import_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m tools.calibrate import",
                                description="Convert a Qualisys or Pose2Sim calibration to the conventions' "
                                            "YAML, or the YAML to Pose2Sim TOML")
    p.add_argument("file", help="the calibration to read")
    p.add_argument("--from", dest="source_format", choices=("qualisys", "pose2sim"),
                   help="read FILE as Qualisys .qca.txt XML or Pose2Sim/Anipose TOML")
    p.add_argument("--to", dest="target_format", choices=("pose2sim",), help="write FILE (our YAML) as Pose2Sim TOML")
    p.add_argument("--cameras", help="comma-separated camera names to keep, in this order (default: all)")
    p.add_argument("--image-size", dest="image_size", action="append", default=[], metavar="NAME=WxH",
                   help="a camera's image size, when its images differ from the calibration (repeatable)")
    p.add_argument("--video", action="append", default=[], metavar="NAME=FILE",
                   help="a camera's video: its image size is taken from it and checked against the calibration "
                        "written (repeatable)")
    p.add_argument("--crop", default="error", choices=("error", "topleft", "centre", "bottomright"),
                   help="what images smaller than calibrated are: the sensor window anchored at its top-left "
                        "(principal point unchanged), centre or bottom-right; default: an error")
    p.add_argument("--out", required=True, help="file to write")
    return p


def parse_videos(items: list[str]) -> dict[str, str]:
    """{camera: video path} of repeated `--video CAMERA=FILE` options (a camera named twice is an error)."""
    videos = dict(_name_value(v, "--video", "CAMERA=VIDEO, e.g. cam01=cam01.mp4") for v in items)
    if len(videos) != len(items):
        raise ToolError("--video: a camera is named twice")
    return videos


def parse_focal_px(items: list[str], names: list[str]) -> list[float] | None:
    """Each camera's focal length (px, in `names` order) of `--focal-px`: one number for every camera,
    or `CAMERA=PX` once per camera (cameras of other lenses); None when none is given."""
    if not items:
        return None
    expected = "PX (every camera) or CAMERA=PX once per camera, e.g. cam01=1450"
    if len(items) == 1 and "=" not in items[0]:
        given = dict.fromkeys(names, items[0])
    else:
        given = dict(_name_value(v, "--focal-px", expected) for v in items)
        if len(given) != len(items):
            raise ToolError("--focal-px: a camera is named twice")
        unknown, missing = sorted(set(given) - set(names)), [n for n in names if n not in given]
        if unknown or missing:
            raise ToolError("--focal-px: " + "; ".join(
                ([f"{', '.join(unknown)}: no such --video camera"] if unknown else []) +
                ([f"no focal length for {', '.join(missing)} (give every camera's, or one number for all)"]
                 if missing else [])))
    out = []
    for name in names:
        try:
            f = float(given[name])
        except ValueError:
            raise ToolError(f"--focal-px {name}={given[name]}: expected {expected}") from None
        if not (np.isfinite(f) and f > 0):
            raise ToolError(f"--focal-px {given[name]}" + (f" ({name})" if len(set(given.values())) > 1 else "")
                            + ": must be a positive number of pixels")
        out.append(f)
    return out


def detect_tracks(videos: dict[str, str], frames: int = 0, min_visibility: float = 0.5,
                  segmentation: bool = False) -> dict:
    """{camera: motion.capture.pose.PoseTrack} of each video's first `frames` frames (0: all), MediaPipe
    keypoints below `min_visibility` missing (segmentation: the silhouette's top above the head too,
    PoseTrack.head_top_px); one line printed per video."""
    from motion.capture.pose import detect_video

    tracks = {}
    for name, video in videos.items():
        if not Path(video).is_file():
            raise ToolError(f"--video {name}={video}: file not found")
        tr = detect_video(video, max_frames=frames, min_visibility=min_visibility, segmentation=segmentation)
        tracks[name] = tr
        print(f"{name}: {video}: {len(tr)} frames, a person in {int(tr.person.sum())}")
    return tracks


def run_refine(args) -> int:
    from motion.capture.multiview import load_camera_group, refine_principal_points
    from motion.capture.pose import KEYPOINT_NAMES, left_right_of_views, stack_tracks

    path = Path(args.file)
    if not path.is_file():
        raise ToolError(f"{path}: file not found")
    videos = parse_videos(args.video)
    if len(videos) < 3:
        raise ToolError(f"refine: give 3 or more cameras' videos (--video CAMERA=FILE), got {len(videos)}: with two, "
                        "every offset across the epipolar lines is one a shift of the person explains")
    full = load_camera_group(path)
    unknown = [n for n in videos if n not in full.names]
    if unknown:
        raise ToolError(f"--video names {', '.join(unknown)}, not among the cameras of {path} "
                        f"({', '.join(full.names)})")
    group = full.subset(list(videos))
    tracks = detect_tracks(videos, args.frames, args.min_visibility)
    for name, tr in tracks.items():
        w, h = tr.image_size
        cam = group.camera(name)
        if (w, h) != (cam.width, cam.height):
            raise ToolError(f"{videos[name]}: the images are {w}x{h} px but camera {name!r} of {path} was calibrated "
                            f"at {cam.width}x{cam.height} px (fit the calibration first: import --image-size/--crop)")
    T = min(len(t) for t in tracks.values())
    if len({len(t) for t in tracks.values()}) > 1:
        print(f"note: the videos differ in length; the first {T} frames of each are used")
    names = group.names
    px, conf, kpx, kconf = stack_tracks([tracks[n] for n in names], KEYPOINT_NAMES, T)
    seen = (conf > 0).sum(axis=0) >= 2
    if seen.sum() < args.min_points:
        raise ToolError(f"refine: only {int(seen.sum())} effector samples are seen by two or more cameras; "
                        f"at least {args.min_points} are needed (a longer take, or one where the person is in view)")
    lr = left_right_of_views(group, px, conf, kpx, kconf)
    rf = refine_principal_points(group, lr.points_px, lr.confidence)
    full.with_cameras(rf.group.cameras).save(args.out)     # cameras without a video stay as they were
    for n, o, b, a, sw in zip(names, rf.offsets, rf.error_before, rf.error_after, lr.swaps_per_view()):
        print(f"{n}: principal point moved by ({o[0]:+.1f}, {o[1]:+.1f}) px; median reprojection error "
              f"{b:.1f} -> {a:.1f} px; left/right swaps undone in {int(sw)} frames")
    print(f"wrote {args.out}")
    return 0


def build_refine_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m tools.calibrate refine",
                                description="Refine the principal points of 3 or more calibrated cameras from a "
                                            "take of a person filmed by them all")
    p.add_argument("file", help="the calibration YAML (camera_count >= 3)")
    p.add_argument("--video", action="append", default=[], metavar="CAMERA=FILE",
                   help="a camera's video of the take (repeatable; 3 or more)")
    p.add_argument("--frames", type=int, default=0, help="use the first N frames of each video (default: all)")
    p.add_argument("--min-visibility", type=float, default=0.5, dest="min_visibility",
                   help="keypoints below this MediaPipe visibility are not used (default 0.5)")
    p.add_argument("--min-points", type=int, default=100, dest="min_points",
                   help="effector samples seen by 2+ cameras needed (default 100)")
    p.add_argument("--out", required=True, help="the refined calibration YAML to write")
    return p


def _track_at(track, idx: np.ndarray):
    """A PoseTrack whose frame i is `track`'s frame idx[i] (-1: no frame there: missing, no person)."""
    from motion.capture.pose import NO_PERSON, PoseTrack

    have = idx >= 0
    j = np.where(have, idx, 0)

    def take(a, fill):
        out = a[j].copy()
        out[~have] = fill
        return out
    return PoseTrack(take(track.effectors_px, np.nan), take(track.effectors_conf, 0), take(track.effectors_reason, NO_PERSON),
                     take(track.keypoints_px, np.nan), take(track.keypoints_conf, 0), take(track.person, False),
                     track.image_size, head_top_px=None if track.head_top_px is None else take(track.head_top_px, np.nan))


def sync_offsets(path: str | None, names: list[str]) -> dict[str, float] | None:
    """{camera: offset s} of a sync file (tools.sync) for these cameras; None without one. A file
    naming a camera that has no video, or lacking one that has, is an error naming the file."""
    from motion.capture.sync import load_sync

    if path is None:
        return None
    if not Path(path).is_file():
        raise ToolError(f"--sync {path}: file not found")
    _, offsets = load_sync(path)
    unknown = sorted(set(offsets) - set(names))
    if unknown:
        raise ToolError(f"{path} names {', '.join(unknown)}, not among the cameras of the videos ({', '.join(names)})")
    missing = [n for n in names if n not in offsets]
    if missing:
        raise ToolError(f"{path} has no offset for {', '.join(missing)} (it has {', '.join(sorted(offsets))})")
    return offsets


def synchronised_tracks(tracks: dict, rates: dict, offsets: dict[str, float] | None) -> dict:
    """Every camera's track at the first camera's frames: frame t of each is the instant of the
    first's frame t, by the offsets (sync_offsets; None: frame by frame, which needs videos of one rate)."""
    from motion.capture.sync import matching_frames

    names = list(tracks)
    if offsets is None:
        if len({round(r, 3) for r in rates.values()}) > 1:
            raise ToolError("the videos' frame rates differ (" + ", ".join(f"{n} {rates[n]:g} fps" for n in names) +
                            "): give their offsets with --sync sync.json (python -m tools.sync)")
        offsets = {n: 0.0 for n in names}
    first = names[0]
    times = np.arange(len(tracks[first])) / rates[first]
    return {n: _track_at(tr, matching_frames(len(tr), rates[n], times, offsets[n] - offsets[first]))
            for n, tr in tracks.items()}


def run_person(args) -> int:
    from media.recordings import video_rate
    from motion.capture.pose import KEYPOINT_NAMES, limb_points, stack_tracks
    from motion.capture.self_calibration import (DEFAULT_FOV_DEG, FOCAL_SEARCH_FOV_DEG, MAX_FOV_DEG, MIN_FOV_DEG,
                                                 angle_between_cameras_deg, calibrate_from_person, focal_from_fov)

    videos = parse_videos(args.video)
    if len(videos) < 2:
        raise ToolError(f"person: give 2 or more cameras' videos (--video CAMERA=FILE), got {len(videos)}")
    if (args.baseline is None) == (args.height is None):
        raise ToolError("person: give one of --baseline METRES (the distance between the first two cameras) and "
                        "--height METRES (the person's height)")
    if args.fov is not None and args.focal_px:
        raise ToolError("person: give --fov or --focal-px, not both")
    if args.fov is not None and not (MIN_FOV_DEG <= args.fov <= MAX_FOV_DEG):
        raise ToolError(f"--fov {args.fov:g}: a camera's field of view is {MIN_FOV_DEG:g}-{MAX_FOV_DEG:g} degrees "
                        "(across the image's longer side)")
    names = list(videos)
    focal_px = parse_focal_px(args.focal_px, names)
    for name, video in videos.items():
        if not Path(video).is_file():
            raise ToolError(f"--video {name}={video}: file not found")
    offsets = sync_offsets(args.sync, names)
    rates = {n: video_rate(v) for n, v in videos.items()}
    # The silhouette's top (MediaPipe's person mask) for the scale from --height: the top of the head.
    tracks = synchronised_tracks(detect_tracks(videos, args.frames, args.min_visibility,
                                               segmentation=args.height is not None), rates, offsets)
    px, conf, kpx, kconf = stack_tracks([tracks[n] for n in names], KEYPOINT_NAMES)
    sizes = [tracks[n].image_size for n in names]
    if focal_px is not None:
        focal = focal_px
    else:
        focal = [focal_from_fov(args.fov if args.fov is not None else DEFAULT_FOV_DEG, *sz) for sz in sizes]
    lpx, lconf = limb_points(px, conf, kpx, kconf)
    # Neither --fov nor --focal-px: the focal lengths estimated where the take determines them
    # (motion.capture.self_calibration's focal_search), the default field of view otherwise.
    search = FOCAL_SEARCH_FOV_DEG if args.fov is None and focal_px is None else None
    res = calibrate_from_person(lpx, lconf, sizes, names, focal, baseline_m=args.baseline, height_m=args.height,
                                refine_focal=args.refine_focal, min_confidence=args.min_visibility,
                                effectors_px=px, effectors_conf=conf, keypoints_px=kpx, keypoints_conf=kconf,
                                focal_search=search, rate_hz=rates[names[0]], same_cameras=args.same_cameras,
                                head_top_px=None if args.height is None else np.stack([tracks[n].head_top_px for n in names]))
    group = res.group
    for cam, f0, err in zip(group.cameras, focal, res.reprojection_px):
        c = cam.centre()
        print(f"{cam.name}: {cam.width}x{cam.height} px, f {cam.K[0, 0]:.1f} px (from {f0:.1f}), median reprojection "
              f"error {err:.1f} px, at ({c[0]:.3f}, {c[1]:.3f}, {c[2]:.3f}) m")
    a, b = group.cameras[0], group.cameras[1]
    print(f"baseline {a.name}-{b.name} {group.baseline():.3f} m, angle between the cameras "
          f"{angle_between_cameras_deg(a, b):.1f} deg, rays at the person {res.parallax_deg:.1f} deg apart (median)")
    for i, cam in enumerate(group.cameras[2:], start=2):
        print(f"{cam.name}: {group.baseline(0, i):.3f} m from {a.name}, "
              f"{angle_between_cameras_deg(a, cam):.1f} deg from its axis")
    print("rotation against " + a.name + " determined to " + ", ".join(
        f"{cam.name} {sd:.2f}" for cam, sd in zip(group.cameras[1:], res.rotation_spread_deg[1:])) + " deg (1 sd)")
    if res.spread_note:
        print(f"warning: {res.spread_note}")
    print(f"{len(res.frames)} frames used; {res.inlier_share:.0%} of the keypoints fit the essential matrix; "
          f"{res.focal_note}; {res.scale_note}; {res.world_note}; RMS reprojection {group.rms:.2f} px; the bones "
          f"stretch {res.bone_stretch:.1%} (median) from frame to frame")
    group.save(args.out)
    print_written(args.out, group)
    return 0


def build_person_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m tools.calibrate person",
                                description="Calibrate 2 or more cameras from a take of a person filmed by them "
                                            "all: no board (motion.capture.self_calibration)")
    p.add_argument("--video", action="append", default=[], metavar="CAMERA=FILE",
                   help="a camera's video of the take (repeatable; 2 or more; the first two set the baseline)")
    p.add_argument("--baseline", type=float, help="the distance between the first two cameras, metres (a tape)")
    p.add_argument("--height", type=float, help="or: the person's height, metres")
    p.add_argument("--fov", type=float, help="the cameras' field of view across the image's longer side, degrees "
                                             "(20-150; default: estimated from the take where the person walks "
                                             "toward and away from the cameras, else 65, a typical phone or webcam)")
    p.add_argument("--focal-px", action="append", default=[], dest="focal_px", metavar="PX | CAMERA=PX",
                   help="or: their focal length, px; per camera, repeated: --focal-px cam01=1450 --focal-px cam02=900")
    p.add_argument("--same-cameras", action="store_true", dest="same_cameras",
                   help="the cameras are one model (identical webcams or phones): one focal length shared by those "
                        "of one image size, refined with the poses (bench/RESULTS.md: the demo's focal -10 %% -> "
                        "within 0.3 %%)")
    p.add_argument("--refine-focal", action="store_true", dest="refine_focal",
                   help="refine the focal lengths with the poses (default: kept as given; on the demo refining "
                        "drifted them long, bench/RESULTS.md)")
    p.add_argument("--sync", help="the videos' offsets (python -m tools.sync); default: frame by frame")
    p.add_argument("--frames", type=int, default=0, help="use the first N frames of each video (default: all)")
    p.add_argument("--min-visibility", type=float, default=0.5, dest="min_visibility",
                   help="keypoints below this MediaPipe visibility are not used (default 0.5)")
    p.add_argument("--out", required=True, help="the calibration YAML to write")
    return p


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    sub = {"import": (build_import_parser, run_import), "refine": (build_refine_parser, run_refine),
           "person": (build_person_parser, run_person)}
    if argv[:1] and argv[0] in sub:
        build, run_sub = sub[argv[0]]
        args = build().parse_args(argv[1:])
        try:
            return run_sub(args)
        except (ToolError, CalibrationError, ValueError, OSError) as exc:
            print(f"calibrate: error: {exc}", file=sys.stderr)
            return 2
    args = build_parser().parse_args(argv)
    if not args.square > 0:
        print("calibrate: error: --square must be positive", file=sys.stderr)
        return 2
    try:
        return run(args)
    except (ToolError, CalibrationError, ValueError) as exc:
        print(f"calibrate: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
