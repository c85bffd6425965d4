"""`cell detect`: JSON, annotations, exit codes, nothing written on bad input."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from cell.base.config import CONFIG_DIR
from cell.cli.app import app
from cell.core.camera import Camera
from cell.core.camera_file import write_camera_file
from helpers.real_views import DATA
from helpers.vision_scenes import corner_errors_px, make_scenes, reference_image
from vision.boards import detect_view, parse_board

runner = CliRunner()
TRUTH = Camera(1429.0, 1429.0, 512.0, 288.0, 1024, 576, "truth", (-0.3, 0.1, 0.0005, -0.0003, 0.0))


def scenes_on_disk(tmp_path, n=4):
    folder = tmp_path / "frames"
    folder.mkdir()
    # Each scene is seeded on its own: render only the n chosen, not the whole test set.
    chosen = [(s, s.image()) for s in make_scenes() if s.camera == "webcam" and not s.bright][:n]
    for s, img in chosen:
        cv2.imwrite(str(folder / f"{s.name}.png"), img)
    ref = tmp_path / "ref.png"
    cv2.imwrite(str(ref), reference_image("webcam"))
    return folder, ref, chosen


@pytest.mark.slow
def test_detect_writes_json_and_annotations(tmp_path):
    folder, ref, chosen = scenes_on_disk(tmp_path)
    out, ann = tmp_path / "out.json", tmp_path / "ann"
    res = runner.invoke(
        app, ["detect", str(folder), "--reference", str(ref), "--json", str(out), "--annotate", str(ann)]
    )
    data = json.loads(out.read_text())
    assert list(data) == [f"{s.name}.png" for s, _ in chosen]
    expected_found = all(s.expect_found for s, _ in chosen)
    assert res.exit_code == (0 if expected_found else 1), res.output
    for s, _ in chosen:
        r = data[f"{s.name}.png"]
        assert set(r) == {"corners", "reason", "rectangularity", "circularity", "ms"}
        if s.expect_found:
            assert r["reason"] is None and r["ms"] > 0
            assert corner_errors_px(np.array(r["corners"]), s.truth_px).max() < 0.6
    assert sorted(p.name for p in ann.iterdir()) == sorted(f"{s.name}.png" for s, _ in chosen)
    annotated = cv2.imread(str(ann / f"{chosen[0][0].name}.png"))
    assert annotated.shape == chosen[0][1].shape and not np.array_equal(annotated, chosen[0][1])


def test_detect_reports_not_found_with_exit_1(tmp_path):
    folder, ref, _ = scenes_on_disk(tmp_path, n=1)
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((576, 1024, 3), 200, np.uint8))
    out = tmp_path / "o.json"
    res = runner.invoke(app, ["detect", str(blank), "--reference", str(ref), "--json", str(out)])
    assert res.exit_code == 1
    assert json.loads(out.read_text())["blank.png"]["reason"] == "no blob"


def test_bad_input_exits_2_and_writes_nothing(tmp_path):
    folder, ref, _ = scenes_on_disk(tmp_path, n=2)
    out = tmp_path / "o.json"
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((576, 1024, 3), 128, np.uint8))
    res = runner.invoke(app, ["detect", str(folder), "--reference", str(blank), "--json", str(out)])
    assert res.exit_code == 2 and "no plate found in the reference image" in res.output
    res = runner.invoke(app, ["detect", str(tmp_path / "missing"), "--reference", str(ref), "--json", str(out)])
    assert res.exit_code == 2 and "missing: does not exist" in res.output
    (folder / "zz_broken.png").write_bytes(b"broken")
    ann = tmp_path / "ann"
    res = runner.invoke(
        app, ["detect", str(folder), "--reference", str(ref), "--json", str(out), "--annotate", str(ann)]
    )
    assert res.exit_code == 2 and "cannot read the image" in res.output
    assert not out.exists() and list(ann.iterdir()) == []
    bad_cfg = tmp_path / "v.yaml"
    bad_cfg.write_text("segmentation: {scale: 2}\n")
    res = runner.invoke(app, ["detect", str(folder), "--reference", str(ref), "--config", str(bad_cfg)])
    assert res.exit_code == 2 and "segmentation.scale" in res.output and not out.exists()


def test_track_keeps_the_correspondence_across_consecutive_frames(tmp_path):
    from cell.core.camera import load_camera
    from cell.core.geometry import pose_from_xyz_rpy
    from helpers.vision_scenes import RECTANGLE
    from vision.render import render_plate

    cam = load_camera("webcam")
    folder = tmp_path / "run"
    folder.mkdir()
    poses = [pose_from_xyz_rpy([0, 0, 0.55], np.deg2rad([0, 0, roll])) for roll in (0, 35, 70, 105)]
    for k, T in enumerate(poses):
        cv2.imwrite(str(folder / f"frame_{k:03d}.png"), render_plate(cam, RECTANGLE, T))
    ref = tmp_path / "ref.png"
    cv2.imwrite(str(ref), reference_image("webcam"))
    truth = RECTANGLE.features_px(cam, poses[-1]).reshape(4, 2)
    first_corner = {}
    for flag in ("--track", None):
        out = tmp_path / f"{flag}.json"
        args = ["detect", str(folder), "--reference", str(ref), "--json", str(out)] + ([flag] if flag else [])
        assert runner.invoke(app, args).exit_code == 0
        first_corner[flag] = np.array(json.loads(out.read_text())["frame_003.png"]["corners"])[0]
    assert np.hypot(*(first_corner["--track"] - truth[0])) < 0.5  # the physical corner 1
    assert np.hypot(*(first_corner[None] - truth[2])) < 0.5  # the first-frame rule: 180 deg flip


def test_an_annotation_that_cannot_be_written_is_exit_2_and_leaves_nothing(tmp_path):
    folder, ref, chosen = scenes_on_disk(tmp_path, n=2)
    out, ann = tmp_path / "o.json", tmp_path / "ann"
    (ann / f"{chosen[1][0].name}.png").mkdir(parents=True)  # the second copy's name is taken by a folder
    res = runner.invoke(
        app, ["detect", str(folder), "--reference", str(ref), "--json", str(out), "--annotate", str(ann)]
    )
    assert res.exit_code == 2 and "--annotate: cannot write" in res.output, res.output
    assert not out.exists() and [p.name for p in ann.iterdir()] == [f"{chosen[1][0].name}.png"]


def distorted_cell(tmp_path: Path) -> Path:
    """The built-in cell whose simulated world renders through a distorted lens (k1 = -0.3)."""
    write_camera_file(tmp_path / "truth.yaml", TRUTH)
    data = yaml.safe_load((CONFIG_DIR / "cell.yaml").read_text())
    data["simulation"]["truth"] = {"camera": "truth.yaml"}
    (tmp_path / "cell.yaml").write_text(yaml.safe_dump(data))
    return tmp_path / "cell.yaml"


@pytest.mark.slow
def test_calibrate_camera_uses_every_real_view_the_classic_finder_reads(tmp_path):
    files = sorted(DATA.glob("right*.jpg"))
    classic = sum(cv2.findChessboardCorners(cv2.imread(str(f), cv2.IMREAD_GRAYSCALE), (9, 6))[0] for f in files)
    res = runner.invoke(
        app,
        [
            "calibrate",
            "camera",
            *map(str, files),
            "--board",
            "checkerboard:9x6:25",
            "--out",
            str(tmp_path / "cam.yaml"),
            "--json",
            str(tmp_path / "cam.json"),
        ],
    )
    assert res.exit_code == 0, res.output
    doc = json.loads((tmp_path / "cam.json").read_text())
    assert doc["views_used"] == classic == 13 and doc["size_px"] == [640, 480], doc["views_rejected"]


@pytest.mark.slow
def test_charuco_partial_views_calibrate_the_distorted_truth(tmp_path):
    """Simulated views of a ChArUco board through a k1 = -0.3 lens, at least a quarter of the board's
    corners outside the image in each: focal within 0.5 %, principal point within 3 px."""
    spec = "charuco:8x6:30:22"
    res = runner.invoke(
        app,
        [
            "calibrate",
            "camera",
            "--source",
            "simulated",
            "--config",
            str(distorted_cell(tmp_path)),
            "--board",
            spec,
            "--outside",
            "0.25",
            "--views",
            "12",
            "--out",
            str(tmp_path / "c.yaml"),
            "--json",
            str(tmp_path / "c.json"),
            "--save-views",
            str(tmp_path / "views"),
        ],
    )
    assert res.exit_code == 0, res.output
    board = parse_board(spec)
    for f in sorted((tmp_path / "views").glob("*.png")):
        view, why = detect_view(cv2.imread(str(f)), board)
        assert why is None and np.isfinite(view).all(axis=1).mean() <= 0.75, f.name
    doc = json.loads((tmp_path / "c.json").read_text())
    assert doc["views_used"] == 12, doc["views_rejected"]
    err = doc["truth_error"]
    assert abs(err["fx_pct"]) < 0.5 and abs(err["fy_pct"]) < 0.5 and err["principal_px"] < 3.0, err


@pytest.mark.parametrize(
    "spec, why",
    [
        ("charuco:8x6:30", "charuco:COLSxROWS:SQUARE_MM:MARKER_MM"),
        ("charuco:8x6:30:40", "MARKER_MM < SQUARE_MM"),
        ("charuco:8x6:30:22:tag99", "unknown dictionary 'tag99'"),
        ("charuco:30x30:30:22:aruco_4x4_50", "more than aruco_4x4_50 has"),
    ],
)
def test_a_bad_charuco_spec_is_bad_input(tmp_path, spec, why):
    res = runner.invoke(
        app, ["calibrate", "camera", str(DATA / "left01.jpg"), "--board", spec, "--out", str(tmp_path / "c.yaml")]
    )
    assert res.exit_code == 2 and "--board" in res.output and why in res.output, res.output
    assert not list(tmp_path.iterdir())


def cell_with(tmp_path: Path, name: str = "cell.yaml", **changes) -> Path:
    """The built-in cell with a fast arm and ``changes`` (top-level keys; ``truth_camera`` sets
    simulation.truth.camera)."""
    data = yaml.safe_load((CONFIG_DIR / "cell.yaml").read_text())
    data["simulation"]["speedup"] = 2000
    if "truth_camera" in changes:
        data["simulation"]["truth"]["camera"] = changes.pop("truth_camera")
    data.update(changes)
    (tmp_path / name).write_text(yaml.safe_dump(data))
    return tmp_path / name


def servo(path: Path, *args: str):
    res = runner.invoke(app, ["servo", "--config", str(path), *args])
    run = Path(next(line.split(": ", 1)[1] for line in res.output.splitlines() if line.startswith("run folder:")))
    stop = json.loads((run / "stop.json").read_text())
    found = [
        json.loads(line)["detection"]["corners_px"] is not None
        for line in (run / "events.jsonl").open()
        if '"detection"' in line
    ]
    return res, stop, found


@pytest.mark.slow
def test_a_real_640x480_camera_servos_the_experiment(tmp_path):
    """config/opencv-left.yaml, calibrated from tests/data/opencv-stereo's real views (k1 -0.31),
    as the PC's camera and the simulated world's: Test 6, the same camera poses, converges (Test 5
    too: docs/bringup.md)."""
    camera = str(CONFIG_DIR / "opencv-left.yaml")
    res, stop, found = servo(cell_with(tmp_path, camera=camera, truth_camera=camera), "--scenario", "test6")
    assert res.exit_code == 0 and stop["reason"] == "converged", res.output
    assert all(found) and stop["summary"]["iterations_to_converge"] <= 45


@pytest.mark.slow
def test_an_apriltag_target_servos_under_the_noisy_webcams_nuisances(tmp_path):
    """vision: {target: apriltag, id: 3, size_m: 0.035} in place of the plate, with noise sigma 12,
    blur 1.5 px and JPEG 60: the tag in every frame of Test 5, converged in at most 45 iterations
    (Test 6 too: docs/vision.md); cell replay finds the run again."""
    path = cell_with(tmp_path, vision={"target": "apriltag", "id": 3, "size_m": 0.035})
    data = yaml.safe_load(path.read_text())
    data["simulation"]["nuisances"] = {"noise_sigma": 12, "blur_sigma_px": 1.5, "jpeg_quality": 60}
    path.write_text(yaml.safe_dump(data))
    res, stop, found = servo(path, "--scenario", "test5")
    assert res.exit_code == 0 and stop["reason"] == "converged", res.output
    assert all(found) and stop["summary"]["iterations_to_converge"] <= 45
    run = next(line.split(": ", 1)[1] for line in res.output.splitlines() if line.startswith("run folder:"))
    res = runner.invoke(app, ["replay", run])  # the tag detector and the desired pose's features again
    assert res.exit_code == 0 and "no differences" in res.output, res.output


def test_views_a_camera_cannot_hold_and_a_reference_of_another_size_are_refused_by_name(tmp_path):
    """A long lens (f = 3000 px) cannot see the whole plate from Test 5's desired camera pose; a
    640x480 truth behind a 1024x576 PC camera; a 640x480 reference for the 1024x576 webcam."""
    write_camera_file(tmp_path / "long.yaml", Camera(3000.0, 3000.0, 512.0, 288.0, 1024, 576, "long"))
    write_camera_file(tmp_path / "small.yaml", Camera(532.0, 532.0, 320.0, 240.0, 640, 480, "small"))
    cv2.imwrite(str(tmp_path / "ref.png"), np.full((480, 640, 3), 200, np.uint8))
    cases = [
        (
            cell_with(tmp_path, "a.yaml", camera="long.yaml", truth_camera="long.yaml"),
            "field 'simulation.scenario' = 'test5': its initial view puts the plate's corners at",
            "camera 'long'",
        ),
        (
            cell_with(tmp_path, "b.yaml", truth_camera="small.yaml"),
            "field 'simulation.truth.camera' = 'small': renders 640x480 px images",
            "takes 1024x576 px",
        ),
        (
            cell_with(tmp_path, "c.yaml", reference={"image": "ref.png"}),
            "field 'reference.image'",
            "is 640x480 px; the camera 'webcam' takes 1024x576 px images",
        ),
    ]
    for path, field, why in cases:
        res = runner.invoke(app, ["servo", "--config", str(path)])
        assert res.exit_code == 2 and field in res.output and why in res.output, res.output


@pytest.mark.parametrize(
    "vision, why",
    [
        ({"target": "apriltag", "id": 3}, "vision.size_m"),
        ({"target": "apriltag", "family": "aruco_4x4_50", "id": 3, "size_m": 0.03}, "vision.family"),
        ({"target": "aruco", "id": 50, "size_m": 0.03}, "field 'vision.id' = 50: tag id 50: family aruco_4x4_50"),
        ({"target": "qr", "id": 1, "size_m": 0.03}, "vision.target"),
        ({"target": "apriltag", "id": 1, "size_m": 0.03, "colour": "red"}, "colour"),
    ],
)
def test_a_bad_target_is_bad_input_naming_its_field(tmp_path, vision, why):
    res = runner.invoke(app, ["servo", "--config", str(cell_with(tmp_path, vision=vision))])
    assert res.exit_code == 2 and why in res.output, res.output


def test_detect_finds_and_draws_a_tag_and_no_other(tmp_path):
    from vision.fiducial import TagTarget, render_tag

    webcam = Camera(1429.0, 1429.0, 512.0, 288.0, 1024, 576, "webcam")
    pose = np.eye(4)
    pose[:3, 3] = [0.0, 0.0, 0.4]
    for name, marker_id in (("mine.png", 3), ("other.png", 4)):
        cv2.imwrite(str(tmp_path / name), render_tag(webcam, TagTarget("apriltag", "tag36h11", marker_id, 0.035), pose))
    out, ann = tmp_path / "out.json", tmp_path / "ann"
    res = runner.invoke(
        app,
        [
            "detect",
            str(tmp_path / "mine.png"),
            str(tmp_path / "other.png"),
            "--tag",
            "apriltag:3",
            "--json",
            str(out),
            "--annotate",
            str(ann),
        ],
    )
    assert res.exit_code == 1 and "tag found in 1 of 2 images" in res.output, res.output
    data = json.loads(out.read_text())
    truth = webcam.project(TagTarget("apriltag", "tag36h11", 3, 0.035).plate.corners_in_camera(pose))
    assert np.abs(np.array(data["mine.png"]["corners"]) - truth).max() < 0.05
    assert data["other.png"] == {**data["other.png"], "corners": None, "reason": "configured tag not in view"}
    drawn = cv2.imread(str(ann / "mine.png"))
    assert (
        drawn[int(truth[0, 1]), int(truth[0, 0])].tolist()
        != cv2.imread(str(tmp_path / "mine.png"))[int(truth[0, 1]), int(truth[0, 0])].tolist()
    )  # the corner's circle is drawn over the tag
    res = runner.invoke(app, ["detect", str(tmp_path / "mine.png"), "--tag", "apriltag:tag36h11:587"])
    assert res.exit_code == 2 and "tag id 587" in res.output, res.output


def test_capture_reference_on_the_simulated_cell_does_not_ask_to_jog(tmp_path):
    """The simulated arm stands at the goal view: a camera that cannot see the whole plate from
    there is told as such, not as a jog to make."""
    write_camera_file(tmp_path / "long.yaml", Camera(3000.0, 3000.0, 512.0, 288.0, 1024, 576, "long"))
    path = cell_with(tmp_path, camera="long.yaml", truth_camera="long.yaml")
    res = runner.invoke(app, ["capture-reference", "--config", str(path), "--out", str(tmp_path / "ref.png")])
    assert res.exit_code == 1 and "no plate found" in res.output, res.output
    assert "test5's goal view" in res.output and "camera 'long'" in res.output and "jog" not in res.output
    assert not (tmp_path / "ref.png").exists()
