"""The ONNX object detector on real ONNX graphs run by onnxruntime.

The models are built here with the ``onnx`` helper API (nothing is downloaded): their
outputs are computed by the runtime from the input tensor — class scores are the channel
means of the letterboxed image times constant weights, boxes are constants shifted by the
image's overall mean — so what comes back depends on the pixels, the letterbox and the
decoding, and the expected values follow from the frame's colour alone.
"""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

onnx = pytest.importorskip("onnx", reason="the ONNX detector tests need onnx (pip install onnx)")
pytest.importorskip("onnxruntime", reason="the ONNX detector tests need onnxruntime (pip install 'rgs[onnx]')")

from onnx import TensorProto, helper, numpy_helper  # noqa: E402

from common.errors import MissingDependency, ModelError  # noqa: E402
from services.perception.models.objects import OBJECT_DETECTORS  # noqa: E402
from services.perception.models.onnx_detector import parse_names  # noqa: E402

OPSET = 17
NAMES = {0: "cup", 1: "bottle", 2: "person"}
W, H = 640, 480  # every test frame; 4:3, so the letterbox pads top and bottom

# YOLO anchors in input pixels: (cx, cy, w, h) and per-class weights on the R, G, B channel means
BOX_A = (100.0, 120.0, 60.0, 80.0)
ANCHORS = [
    (BOX_A, (1.0, 0.0, 0.0)),  # 0: cup
    ((103.0, 121.0, 60.0, 80.0), (0.9, 0.0, 0.0)),  # 1: near-duplicate of 0, lower score: suppressed
    ((220.0, 200.0, 50.0, 40.0), (0.8, 0.0, 0.0)),  # 2: a second cup
    ((250.0, 100.0, 30.0, 30.0), (0.3, 0.0, 0.0)),  # 3: a faint cup (under the default threshold)
    (BOX_A, (0.0, 1.0, 0.0)),  # 4: a bottle in box A (another class: kept by per-class NMS)
    ((60.0, 200.0, 40.0, 90.0), (0.0, 0.0, 1.0)),  # 5: a person (skipped by default)
    ((0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),  # 6, 7: padding columns, score 0
    ((0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
]
SHIFT = (20.0, 0.0, 10.0, 0.0)  # cx and w grow by this times the image's mean (0..1)

RED, YELLOW, BLUE = (255, 0, 0), (255, 255, 0), (0, 0, 255)


# --------------------------------------------------------------------------- model builders


def _const(name: str, array: np.ndarray) -> TensorProto:
    return numpy_helper.from_array(np.asarray(array, dtype=np.float32), name)


def _input(shape) -> onnx.ValueInfoProto:
    return helper.make_tensor_value_info("images", TensorProto.FLOAT, list(shape))


def _save(path, nodes, inputs, outputs, inits, metadata: dict[str, str] | None = None) -> str:
    graph = helper.make_graph(nodes, "detector", inputs, outputs, inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="rgs-tests")
    model.ir_version = 8
    if metadata:
        helper.set_model_props(model, metadata)
    onnx.checker.check_model(model, full_check=True)
    onnx.save(model, str(path))
    return str(path)


def _channel_means() -> list:
    """images (1, 3, H, W) → chan (1, 3, 1) channel means and mean (1, 1, 1) overall mean."""
    return [
        helper.make_node("ReduceMean", ["images"], ["chan4"], axes=[2, 3], keepdims=1),
        helper.make_node("Reshape", ["chan4", "shape3"], ["chan"]),
        helper.make_node("ReduceMean", ["chan"], ["mean"], axes=[1], keepdims=1),
    ]


def yolo_model(path, input_shape=(1, 3, 320, 320), metadata=None, extra_rows: int = 0, output_shape=None) -> str:
    """A YOLOv8-layout model: output0 (1, 4 + 3 + extra_rows, N)."""
    boxes = np.array([a[0] for a in ANCHORS], dtype=np.float32).T[None]  # (1, 4, N)
    weights = np.array([a[1] for a in ANCHORS], dtype=np.float32).T[None]  # (1, 3, N)
    shift = np.repeat(np.array(SHIFT, dtype=np.float32)[None, :, None], len(ANCHORS), axis=2)
    inits = [
        _const("boxes", boxes),
        _const("weights", weights),
        _const("shift", shift),
        numpy_helper.from_array(np.array([1, 3, 1], dtype=np.int64), "shape3"),
    ]
    nodes = _channel_means() + [
        helper.make_node("Mul", ["chan", "weights"], ["scores"]),
        helper.make_node("Mul", ["mean", "shift"], ["moved"]),
        helper.make_node("Add", ["boxes", "moved"], ["xywh"]),
    ]
    parts = ["xywh", "scores"]
    if extra_rows:  # mask coefficients of a segmentation export: large, not class scores
        inits.append(_const("coeffs", np.full((1, extra_rows, len(ANCHORS)), 5.0)))
        parts.append("coeffs")
    nodes.append(helper.make_node("Concat", parts, ["output0"], axis=1))
    out = helper.make_tensor_value_info(
        "output0", TensorProto.FLOAT, list(output_shape or (1, 7 + extra_rows, len(ANCHORS)))
    )
    return _save(path, nodes, [_input(input_shape)], [out], inits, metadata)


# end-to-end rows: x0, y0, x1, y1 (input pixels), weights on the channel means → score, class
E2E_ROWS = [
    ((40.0, 100.0, 120.0, 180.0), (1.0, 0.0, 0.0), 0),
    ((60.0, 110.0, 140.0, 190.0), (0.95, 0.0, 0.0), 1),  # overlaps row 0: kept (the model suppressed already)
    ((200.0, 150.0, 260.0, 220.0), (0.3, 0.0, 0.0), 0),  # faint
    ((0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0),  # padding
]
E2E_SHIFT = (10.0, 0.0, 10.0, 0.0)  # x0 and x1 move by this times the image's mean


def end_to_end_model(path, metadata=None) -> str:
    """An end-to-end-layout model: output0 (1, N, 6)."""
    n = len(E2E_ROWS)
    inits = [
        _const("boxes", np.array([r[0] for r in E2E_ROWS])[None]),  # (1, N, 4)
        _const("weights", np.array([r[1] for r in E2E_ROWS])[None]),  # (1, N, 3)
        _const("classes", np.array([[r[2]] for r in E2E_ROWS])[None]),  # (1, N, 1)
        _const("shift", np.tile(np.array(E2E_SHIFT), (1, n, 1))),  # (1, N, 4)
        numpy_helper.from_array(np.array([1, 3, 1], dtype=np.int64), "shape3"),
    ]
    nodes = _channel_means() + [
        helper.make_node("MatMul", ["weights", "chan"], ["score"]),  # (1, N, 1)
        helper.make_node("Mul", ["mean", "shift"], ["moved"]),
        helper.make_node("Add", ["boxes", "moved"], ["xyxy"]),
        helper.make_node("Concat", ["xyxy", "score", "classes"], ["output0"], axis=2),
    ]
    out = helper.make_tensor_value_info("output0", TensorProto.FLOAT, [1, n, 6])
    return _save(path, nodes, [_input((1, 3, 320, 320))], [out], inits, metadata)


# --------------------------------------------------------------------------- expectations


def frame(colour) -> np.ndarray:
    return np.full((H, W, 3), colour, dtype=np.uint8)


def letterbox_geometry(in_h: int, in_w: int) -> tuple[float, tuple[float, float], float]:
    """(scale, pad, fraction of the input covered by the frame) for a W×H frame."""
    scale = min(in_h / H, in_w / W)
    nw, nh = W * scale, H * scale
    return scale, ((in_w - nw) / 2, (in_h - nh) / 2), nw * nh / (in_w * in_h)


def channel_means(colour, fraction: float) -> np.ndarray:
    """Means of the letterboxed input's channels (0..1): the frame's colour and grey 114 borders."""
    return fraction * np.asarray(colour) / 255.0 + (1 - fraction) * 114 / 255.0


def yolo_expected(index: int, colour, in_h: int = 320, in_w: int = 320) -> tuple[tuple[float, ...], float]:
    """(box in frame pixels, score) of anchor ``index`` for a frame of one colour."""
    scale, (px, py), fraction = letterbox_geometry(in_h, in_w)
    means = channel_means(colour, fraction)
    (cx, cy, bw, bh), weights = ANCHORS[index]
    m = means.mean()
    cx, bw = cx + SHIFT[0] * m, bw + SHIFT[2] * m
    box = (
        (cx - bw / 2 - px) / scale,
        (cy - bh / 2 - py) / scale,
        (cx + bw / 2 - px) / scale,
        (cy + bh / 2 - py) / scale,
    )
    return box, float(np.dot(weights, means))


def detector(model: str, **kw):
    return OBJECT_DETECTORS["onnx"](model_path=model, **kw)


def run(det, colour, exclude=None):
    from common.geometry import PinholeCamera

    return det.detect(frame(colour), None, PinholeCamera(W, H, 500.0, 500.0, W / 2, H / 2), exclude)


def assert_found(found, expected: list[tuple[str, int]], colour, in_h: int = 320, in_w: int = 320):
    """``found`` are exactly the anchors ``expected`` ((label, anchor index)), in any order."""
    assert sorted(d.label for d in found) == sorted(label for label, _ in expected)
    for label, index in expected:
        box, score = yolo_expected(index, colour, in_h, in_w)
        match = [d for d in found if d.label == label and np.allclose(d.box, box, atol=0.05)]
        assert match, f"{label} at {np.round(box, 2)} not among {[(d.label, np.round(d.box, 2)) for d in found]}"
        assert match[0].score == pytest.approx(score, abs=1e-3)  # float32 means over up to 640x640 pixels


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    d = tmp_path_factory.mktemp("onnx")
    names = {"names": str(NAMES), "imgsz": "[320, 320]", "stride": "32", "task": "detect"}
    return {
        "yolo": yolo_model(d / "yolo.onnx", metadata=names),
        "plain": yolo_model(d / "plain.onnx"),
        "rect": yolo_model(d / "rect.onnx", input_shape=(1, 3, 256, 320), metadata={"names": str(NAMES)}),
        "dynamic": yolo_model(
            d / "dynamic.onnx",
            input_shape=("batch", 3, "height", "width"),
            metadata={"names": str(NAMES)},
            output_shape=("batch", 7, "anchors"),
        ),
        "dynamic_imgsz": yolo_model(
            d / "dynamic_imgsz.onnx",
            input_shape=("batch", 3, "height", "width"),
            metadata={"names": str(NAMES), "imgsz": "[320, 320]"},
            output_shape=("batch", 7, "anchors"),
        ),
        "seg": yolo_model(d / "seg.onnx", metadata={"names": str(NAMES)}, extra_rows=32),
        "e2e": end_to_end_model(d / "e2e.onnx", metadata={"names": str({0: "cup", 1: "bottle"})}),
        "e2e_plain": end_to_end_model(d / "e2e_plain.onnx"),
        "dir": d,
    }


# --------------------------------------------------------------------------- YOLO layout


def test_yolo_boxes_come_back_in_frame_pixels_and_nms_removes_the_duplicate(models):
    det = detector(models["yolo"])
    found = run(det, RED)
    # anchor 1 overlaps anchor 0 (same class, lower score); anchor 3 is under 0.4; the bottle's
    # score is the green mean (borders only): under 0.4
    assert_found(found, [("cup", 0), ("cup", 2)], RED)
    a = next(d for d in found if d.score > 0.8)
    assert a.mask.shape == (H, W) and a.mask.sum() == pytest.approx(
        (a.box[2] - a.box[0]) * (a.box[3] - a.box[1]), rel=0.05
    )


def test_yolo_nms_is_per_class(models):
    """A yellow frame makes box A both a cup and a bottle: both are kept."""
    assert_found(run(detector(models["yolo"]), YELLOW), [("cup", 0), ("cup", 2), ("bottle", 4)], YELLOW)


@pytest.mark.parametrize(
    ("min_score", "expected"),
    [
        (0.2, [("cup", 0), ("cup", 2), ("cup", 3)]),
        (0.4, [("cup", 0), ("cup", 2)]),
        (0.75, [("cup", 0)]),
        (0.95, []),
    ],
)
def test_yolo_score_threshold(models, min_score, expected):
    assert_found(run(detector(models["yolo"], min_score=min_score), RED), expected, RED)


def test_people_are_skipped_unless_asked_for(models):
    assert run(detector(models["yolo"]), BLUE) == []
    assert_found(run(detector(models["yolo"], skip_classes=()), BLUE), [("person", 5)], BLUE)


def test_people_masks_are_cut_out_of_object_masks(models):
    exclude = np.zeros((H, W), dtype=bool)
    exclude[:, :150] = True
    found = run(detector(models["yolo"]), RED, exclude)
    assert found and all(not (d.mask & exclude).any() for d in found)


@pytest.mark.parametrize(
    ("model", "in_h", "in_w"),
    [
        ("rect", 256, 320),  # static non-square input
        ("dynamic", 640, 640),  # dynamic input, no imgsz: 640
        ("dynamic_imgsz", 320, 320),  # dynamic input, size from the metadata
    ],
)
def test_input_size_from_the_model(models, model, in_h, in_w):
    assert_found(run(detector(models[model]), RED), [("cup", 0), ("cup", 2)], RED, in_h, in_w)


def test_segmentation_rows_after_the_classes_are_not_scores(models):
    """With 3 names in the metadata, 32 mask-coefficient rows (value 5) do not become classes."""
    assert_found(run(detector(models["seg"]), RED), [("cup", 0), ("cup", 2)], RED)


def test_names_come_from_a_labels_file_or_are_numbered(models, tmp_path):
    assert {d.label for d in run(detector(models["plain"]), RED)} == {"class 0"}
    labels = tmp_path / "labels.txt"
    labels.write_text("mug\nflask\nperson\n\n")
    assert {d.label for d in run(detector(models["plain"], labels=str(labels)), YELLOW)} == {"mug", "flask"}
    # a labels file wins over the metadata
    assert {d.label for d in run(detector(models["yolo"], labels=str(labels)), RED)} == {"mug"}


def test_parse_names_reads_what_ultralytics_writes():
    assert parse_names("{0: 'person', 1: 'bicycle', 2: 'traffic light'}") == {
        0: "person",
        1: "bicycle",
        2: "traffic light",
    }
    assert parse_names("['a', 'b']") == {0: "a", 1: "b"}


# --------------------------------------------------------------------------- end-to-end layout


def test_end_to_end_layout(models):
    scale, (px, py), fraction = letterbox_geometry(320, 320)
    means = channel_means(RED, fraction)
    found = run(detector(models["e2e"]), RED)
    # rows 0 and 1 overlap but are both kept: an end-to-end model has suppressed already
    assert sorted(d.label for d in found) == ["bottle", "cup"]
    for (box, weights, _cls), d in zip(E2E_ROWS[:2], sorted(found, key=lambda d: d.label != "cup")):
        moved = np.add(box, np.multiply(E2E_SHIFT, means.mean()))
        expected = ((moved[0] - px) / scale, (moved[1] - py) / scale, (moved[2] - px) / scale, (moved[3] - py) / scale)
        assert d.box == pytest.approx(expected, abs=0.05)
        assert d.score == pytest.approx(float(np.dot(weights, means)), abs=1e-3)
    assert len(run(detector(models["e2e"], min_score=0.2), RED)) == 3
    assert {d.label for d in run(detector(models["e2e_plain"]), RED)} == {"class 0", "class 1"}


# --------------------------------------------------------------------------- the perception pipeline


def test_rgs_perceive_with_an_onnx_detector_anchors_objects_in_3d(models, tmp_path, capsys):
    """``rgs perceive --objects onnx --object-model F``: the registry builds the detector, its
    boxes become object candidates, and each is anchored at the depth inside its box."""
    import cv2

    from common.geometry import transform_points
    from services.cli import main
    from services.perception.camera import robot_camera

    box_a, _ = yolo_expected(0, RED)
    box_b, _ = yolo_expected(2, RED)
    depth = np.full((H, W), 1.2, dtype=np.float32)
    x0, y0, x1, y1 = (int(v) for v in box_a)
    depth[y0 - 4 : y1 + 4, x0 - 4 : x1 + 4] = 0.8  # box A stands nearer than the wall behind
    image, depth_file = tmp_path / "red.png", tmp_path / "depth.npy"
    cv2.imwrite(str(image), cv2.cvtColor(frame(RED), cv2.COLOR_RGB2BGR))
    np.save(depth_file, depth)
    rc = main(
        [
            "perceive",
            "--image",
            str(image),
            "--depth",
            str(depth_file),
            "--objects",
            "onnx",
            "--object-model",
            models["yolo"],
            "--faces",
            "haar",
            "--json",
            "--out",
            str(tmp_path / "marked.jpg"),
        ]
    )
    assert rc == 0
    scene = json.loads(capsys.readouterr().out)
    objects = [c for c in scene["candidates"] if c["category"] == "object"]
    assert sorted(c["label"] for c in objects) == ["cup", "cup"]
    camera = robot_camera().scaled(W, H)
    cam_from_base = np.linalg.inv(camera.T_base_cam)
    for box, z in ((box_a, 0.8), (box_b, 1.2)):
        c = next(c for c in objects if np.allclose(c["box"], box, atol=0.05))
        assert c["depth_valid"] and c["point_3d"] is not None
        p = transform_points(cam_from_base, np.array(c["point_3d"]))
        assert p[2] == pytest.approx(z, abs=1e-3)
        u, v = camera.fx * p[0] / p[2] + camera.cx, camera.fy * p[1] / p[2] + camera.cy
        assert (u, v) == pytest.approx(((box[0] + box[2]) / 2, (box[1] + box[3]) / 2), abs=0.05)
    assert "cup" in scene["description"]


# --------------------------------------------------------------------------- errors


def test_missing_model_file(tmp_path):
    missing = tmp_path / "nothing.onnx"
    with pytest.raises(ModelError, match=f"{missing}.*does not exist"):
        detector(str(missing))
    with pytest.raises(ModelError, match="needs a model file"):
        OBJECT_DETECTORS["onnx"]()


def test_missing_labels_file(models, tmp_path):
    with pytest.raises(ModelError, match=f"labels file {tmp_path / 'no.txt'}.*does not exist"):
        detector(models["yolo"], labels=str(tmp_path / "no.txt"))


def test_corrupt_model_file(tmp_path):
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"this is not an ONNX protobuf" * 10)
    det = detector(str(bad))
    with pytest.raises(ModelError, match=f"cannot load ONNX model {bad}"):
        run(det, RED)


def _plain_output_model(path, out_shape, declared=None) -> str:
    """images → ReduceMean + Reshape to ``out_shape`` (declared as ``declared``)."""
    nodes = [
        helper.make_node("ReduceMean", ["images"], ["m"], axes=[0, 1, 2, 3], keepdims=0),
        helper.make_node("Expand", ["m", "shape"], ["output0"]),
    ]
    inits = [numpy_helper.from_array(np.array(out_shape, dtype=np.int64), "shape")]
    out = helper.make_tensor_value_info("output0", TensorProto.FLOAT, list(declared or out_shape))
    return _save(path, nodes, [_input((1, 3, 64, 64))], [out], inits)


@pytest.mark.parametrize("shape", [(1, 10), (1, 4, 100), (2, 84, 100), (1, 84, 100, 1)])
def test_unexpected_output_shape_is_named(tmp_path, shape):
    model = _plain_output_model(tmp_path / "odd.onnx", shape)
    with pytest.raises(
        ModelError, match=rf"{model}: output 'output0' has shape \({', '.join(map(str, shape))},?\); expected"
    ):
        run(detector(model), RED)


def test_unexpected_output_shape_found_when_run(tmp_path):
    """A dynamic output shape passes at load; the shape the runtime returns is checked."""
    model = _plain_output_model(tmp_path / "odd.onnx", (1, 3, 1), declared=("a", "b", "c"))
    with pytest.raises(ModelError, match=rf"{model}: output 'output0' has shape \(1, 3, 1\)"):
        run(detector(model), RED)


def test_nhwc_input_is_refused(tmp_path):
    nodes = [
        helper.make_node("Transpose", ["images"], ["nchw"], perm=[0, 3, 1, 2]),
        helper.make_node("ReduceMean", ["nchw"], ["m"], axes=[0, 1, 2, 3], keepdims=0),
        helper.make_node("Expand", ["m", "shape"], ["output0"]),
    ]
    inits = [numpy_helper.from_array(np.array([1, 7, 10], dtype=np.int64), "shape")]
    model = _save(
        tmp_path / "nhwc.onnx",
        nodes,
        [_input((1, 320, 320, 3))],
        [helper.make_tensor_value_info("output0", TensorProto.FLOAT, [1, 7, 10])],
        inits,
    )
    with pytest.raises(
        ModelError, match=rf"{model}: input 'images' has shape \[1, 320, 320, 3\]; expected \(1, 3, H, W\)"
    ):
        run(detector(model), RED)


def test_onnxruntime_missing_names_the_install(models, monkeypatch):
    monkeypatch.setitem(sys.modules, "onnxruntime", None)  # import fails as if not installed
    with pytest.raises(MissingDependency, match=r"'onnxruntime' is not installed: pip install 'rgs\[onnx\]'"):
        run(detector(models["yolo"]), RED)
