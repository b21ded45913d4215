"""The single-shot detector's parts (boxes, matching, NMS, loss, pruning), its preprocessing, its weights files,
the colour baseline, its data set and the shipped weights on freshly rendered frames."""

from __future__ import annotations

import json
import math

import gymnasium as gym
import numpy as np
import pytest
import torch

import mobimanip  # noqa: F401  (registers the envs)
from mobimanip.classical.detection.boxes import batched_nms, box_iou, decode, default_boxes, encode, match, nms
from mobimanip.classical.detection.detector import SHIPPED_WEIGHTS, Detector, load_detector
from mobimanip.classical.detection.loss import match_batch, multibox_loss
from mobimanip.classical.detection.model import SSD, DetectorSpec, parameter_count
from mobimanip.classical.detection.output import Detection, depth_at_box, detection_vector
from mobimanip.classical.detection.preprocess import RAW, Preprocessing
from mobimanip.training.detector_prune import channel_importance, prune_block, spec_parameters, width_for_reduction

CLASSES = ("a", "b", "c")


def small_spec(**kwargs: object) -> DetectorSpec:
    return DetectorSpec(classes=CLASSES, **kwargs)


def random_boxes(rng: np.random.Generator, n: int, width: float = 160, height: float = 120) -> torch.Tensor:
    x0, y0 = rng.uniform(0, width - 6, n), rng.uniform(0, height - 6, n)
    w, h = rng.uniform(4, width - x0), rng.uniform(4, height - y0)
    return torch.tensor(np.c_[x0, y0, x0 + w, y0 + h], dtype=torch.float32)


# -- boxes -----------------------------------------------------------------------------------------------------
def test_encode_decode_round_trip() -> None:
    rng = np.random.default_rng(0)
    boxes = random_boxes(rng, 200)
    defaults = torch.tensor(np.c_[rng.uniform(0, 160, 200), rng.uniform(0, 120, 200), rng.uniform(5, 100, (200, 2))],
                            dtype=torch.float32)
    assert torch.allclose(decode(encode(boxes, defaults), defaults), boxes, atol=1e-3)


def test_default_boxes_tile_the_image() -> None:
    spec = small_spec()
    boxes = default_boxes(spec.image_size, spec.boxes, spec.grid_sizes())
    per_map = [rows * cols * b.boxes_per_cell for (rows, cols), b in zip(spec.grid_sizes(), spec.boxes, strict=True)]
    assert len(boxes) == sum(per_map)
    first = boxes[: per_map[0]]
    assert first[:, 0].min() > 0 and first[:, 0].max() < 160 and first[:, 1].max() < 120
    assert torch.allclose(first[0, 2] * first[0, 3], torch.tensor(12.0 ** 2))  # size 12, aspect 1
    assert SSD(spec).defaults.shape == boxes.shape


def test_every_ground_truth_box_gets_a_default_box() -> None:
    rng = np.random.default_rng(1)
    spec = small_spec()
    defaults = default_boxes(spec.image_size, spec.boxes, spec.grid_sizes())
    for _ in range(20):
        k = int(rng.integers(1, 8))
        truth = random_boxes(rng, k)
        truth[0] = torch.tensor([10.0, 10.0, 13.0, 14.0])  # a tiny one: no default box reaches IoU 0.5
        labels = torch.tensor(rng.integers(1, 4, k))
        matched, offsets = match(truth, labels, defaults)
        decoded = decode(offsets, defaults)
        for g in range(k):
            mine = (matched == labels[g]) & (box_iou(decoded, truth[g : g + 1])[:, 0] > 0.999)
            assert mine.any(), f"ground-truth box {truth[g].tolist()} has no default box"
    empty_labels, _ = match(torch.zeros(0, 4), torch.zeros(0, dtype=torch.long), defaults)
    assert not empty_labels.any()


def test_nms_hand_cases() -> None:
    boxes = torch.tensor([[0.0, 0.0, 10.0, 10.0], [1.0, 0.0, 11.0, 10.0], [20.0, 20.0, 30.0, 30.0],
                          [0.0, 0.0, 10.0, 20.0]])
    scores = torch.tensor([0.6, 0.9, 0.5, 0.4])
    # box 1 (best) overlaps box 0 by 9/11 > 0.45 and box 3 by 9/21 < 0.45; box 2 overlaps none
    assert nms(boxes, scores, 0.45).tolist() == [1, 2, 3]
    assert nms(boxes, scores, 0.95).tolist() == [1, 0, 2, 3]
    assert nms(boxes, scores, 0.3).tolist() == [1, 2]
    # boxes of different classes never suppress each other: box 0 survives beside box 1 of another class, and
    # suppresses box 3 (IoU 0.5) of its own
    classes = torch.tensor([0, 1, 0, 0])
    assert batched_nms(boxes, scores, classes, 0.45).tolist() == [1, 0, 2]
    assert nms(torch.zeros(0, 4), torch.zeros(0), 0.5).numel() == 0
    assert batched_nms(torch.zeros(0, 4), torch.zeros(0), torch.zeros(0, dtype=torch.long), 0.5).numel() == 0


def test_hard_negative_mining_keeps_three_negatives_per_positive() -> None:
    labels = torch.zeros(1, 20, dtype=torch.long)
    labels[0, 0] = 1
    offsets = torch.zeros(1, 20, 4)
    locs = torch.zeros(1, 20, 4)
    confs = torch.zeros(1, 20, 4)
    confs[0, 1:, 2] = torch.arange(19, dtype=torch.float32)  # negatives ever more confidently wrong
    loss, parts = multibox_loss(locs, confs, labels, offsets)
    per_box = torch.nn.functional.cross_entropy(confs[0], labels[0], reduction="none")
    expected = per_box[0] + per_box[1:].sort(descending=True).values[:3].sum()
    assert parts["box"] == 0.0
    assert parts["class"] == pytest.approx(float(expected), rel=1e-5)
    assert float(loss) == pytest.approx(float(expected), rel=1e-5)


def test_detector_learns_one_frame() -> None:
    """Behaviour, not wiring: a few dozen steps on one frame put a box of the right class on its object."""
    torch.manual_seed(0)
    spec = small_spec(score_threshold=0.5)
    model = SSD(spec)
    image = torch.full((1, 3, 120, 160), 0.2)
    image[:, 0, 40:80, 60:90] = 0.9  # a red block
    truth = [(torch.tensor([[60.0, 40.0, 90.0, 80.0]]), torch.tensor([2]))]
    labels, offsets = match_batch(truth, model.defaults)
    optimiser = torch.optim.Adam(model.parameters(), lr=3e-3)
    first = None
    for _ in range(80):
        locs, confs = model(image)
        loss, _ = multibox_loss(locs, confs, labels, offsets)
        first = float(loss.detach()) if first is None else first
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    assert float(loss.detach()) < 0.2 * first
    model.eval()
    found = model.detect(image)[0]
    assert len(found["boxes"]) >= 1 and int(found["classes"][0]) == 1  # class 2 is "b", index 1
    assert float(box_iou(found["boxes"][:1], truth[0][0])[0, 0]) >= 0.5


def test_spec_rejects_inconsistent_architectures() -> None:
    with pytest.raises(ValueError, match="stride"):
        DetectorSpec(classes=CLASSES, strides=(2, 2, 1, 2, 1, 2, 3))
    with pytest.raises(ValueError, match="boxes say"):
        DetectorSpec(classes=CLASSES, taps=(2, 5, 6))
    with pytest.raises(ValueError, match="distinct"):
        DetectorSpec(classes=("a", "a"))
    spec = small_spec()
    assert DetectorSpec.from_dict(json.loads(json.dumps(spec.to_dict()))) == spec


# -- pruning ---------------------------------------------------------------------------------------------------
def test_pruning_a_dead_channel_changes_nothing() -> None:
    torch.manual_seed(0)
    model = SSD(small_spec()).eval()
    image = torch.rand(2, 3, 120, 160)
    for block in (2, 4, 6):  # inside the backbone, and tapped blocks with heads reading them
        with torch.no_grad():  # channel 3 of the block outputs ReLU(0) = 0 whatever the input
            model.blocks[block][0].weight[3] = 0.0
            model.blocks[block][1].weight[3] = 0.0
            model.blocks[block][1].bias[3] = 0.0
        assert channel_importance(model, block)[3] == 0.0
        keep = torch.tensor([c for c in range(model.spec.widths[block]) if c != 3])
        pruned = prune_block(model, block, keep).eval()
        assert pruned.spec.widths[block] == model.spec.widths[block] - 1
        assert parameter_count(pruned) < parameter_count(model)
        with torch.no_grad():
            for a, b in zip(model(image), pruned(image), strict=True):
                assert torch.allclose(a, b, atol=1e-5)
        model = pruned


def test_width_for_reduction_frees_what_is_asked() -> None:
    spec = small_spec()
    width = width_for_reduction(spec, 6, 20_000, spec_parameters, min_channels=8)
    assert width is not None and width < spec.widths[6]
    widths = list(spec.widths)
    widths[6] = width
    assert spec_parameters(spec) - spec_parameters(spec.with_widths(tuple(widths))) >= 20_000
    widths[6] = width + 1
    assert spec_parameters(spec) - spec_parameters(spec.with_widths(tuple(widths))) < 20_000
    assert width_for_reduction(spec, 0, 10 ** 7, spec_parameters, min_channels=8) is None


def test_latency_table_layers_are_the_networks_layers() -> None:
    """The look-up table's layers have the channels and input sizes the network's own modules see, and the estimate
    is the sum of its entries, each measured once."""
    from mobimanip.training.detector_latency import LatencyTable, layer_shapes

    spec = small_spec(widths=(8, 16, 16, 24, 24, 32, 40))
    model = SSD(spec).eval()
    seen = []
    for module in [*model.blocks, *model.loc_heads]:
        module.register_forward_hook(lambda m, args, out: seen.append(tuple(args[0].shape[1:])))
    with torch.no_grad():
        model(torch.rand(1, 3, 120, 160))
    layers = list(layer_shapes(spec))
    assert [(key[1], h, w) for key, h, w in layers] == seen
    blocks = [key for key, _, _ in layers if key[0] == "block"]
    assert [key[2] for key in blocks] == list(spec.widths) and [key[3] for key in blocks] == list(spec.strides)
    n_classes = len(spec.classes) + 1
    for (key, _, _), head in zip(layers[len(blocks):], model.conf_heads, strict=True):
        assert key[3] == head.out_channels and head.out_channels % n_classes == 0
    table = LatencyTable(repeats=3, warmup=1)
    estimate = table.estimate_ms(spec)
    assert len(table.entries) == len(layers) and estimate == pytest.approx(sum(table.entries.values()))
    frozen = dict(table.entries)
    assert table.estimate_ms(spec) == estimate and table.entries == frozen  # not measured again
    # Three orders of magnitude of arithmetic apart, the table orders two layers as a clock does.
    assert table.layer_ms(("block", 64, 128, 1), 60, 80) > table.layer_ms(("block", 3, 4, 1), 8, 8)


def test_pruning_meets_both_budgets_and_logs_each_iteration(tmp_path) -> None:
    """A short pruning run ends within its latency and parameter budgets (as its look-up table and the count say),
    each iteration freeing the share of the resource furthest above its budget, and the saved weights load with
    the pruned widths."""
    from mobimanip.training.detector_data import write_dataset
    from mobimanip.training.detector_prune import PruneConfig, prune_detector
    from mobimanip.training.detector_train import DetectorTrainConfig, train_detector

    data = tmp_path / "data"
    write_dataset(data, 6, seed=9, pose_episodes=1, progress=False)
    weights = train_detector(data, tmp_path / "trained", DetectorTrainConfig(max_steps=2, max_minutes=None,
                                                                             batch_size=2, eval_every=100),
                             progress=False)
    config = PruneConfig(target_parameters=0.7, target_latency=0.8, step_share=0.2, latency_step_share=0.15,
                         short_steps=1, final_minutes=0.01)
    prune_detector(weights, data, tmp_path / "pruned", config, progress=False)
    log = json.loads((tmp_path / "pruned" / "prune.json").read_text())
    start, end = log["start"], log["end"]
    assert log["stopped"] == "every budget met"
    assert end["parameters"] <= 0.7 * start["parameters"] and end["latency_ms"] <= 0.8 * start["latency_ms"]
    budgets = {"parameters": 0.7, "latency_ms": 0.8}
    before = start
    assert log["iterations"]
    for it in log["iterations"]:  # each works on the resource furthest above its budget, and frees its share
        excess = {name: before[name] / (share * start[name]) for name, share in budgets.items()}
        assert it["resource"] == max(excess, key=excess.__getitem__) and excess[it["resource"]] > 1.0
        assert before[it["resource"]] - it[it["resource"]] >= it["amount"] - 1e-9
        assert all(p[it["resource"]] <= before[it["resource"]] - it["amount"] + 1e-9 for p in it["proposals"])
        before = it
    assert log["latency_table_ms"] and all(row["ms"] > 0 for row in log["latency_table_ms"])
    pruned = load_detector(tmp_path / "pruned" / "detector.pt")
    assert list(pruned.spec.widths) == end["widths"] == log["iterations"][-1]["widths"]
    for it in log["iterations"]:  # the family of networks, one per budget step
        kept = load_detector(tmp_path / "pruned" / "iterations" / f"iteration{it['iteration']}.pt")
        assert list(kept.spec.widths) == it["widths"]
    assert PruneConfig(target_parameters=None, target_latency=0.5).target_parameters is None
    with pytest.raises(ValueError, match="needs a budget"):
        PruneConfig(target_parameters=None, target_latency=None)
    with pytest.raises(ValueError, match="target_latency must be in"):
        PruneConfig(target_latency=1.5)


# -- preprocessing ---------------------------------------------------------------------------------------------
def test_preprocessing_brightens_dark_frames_only() -> None:
    rng = np.random.default_rng(0)
    dark = np.clip(rng.normal(30, 6, (120, 160, 3)), 0, 255).astype(np.uint8)
    dark[40:80, 60:100] = (45, 35, 20)
    bright = np.clip(rng.normal(120, 6, (120, 160, 3)), 0, 255).astype(np.uint8)
    paper = Preprocessing()
    out = paper(dark)
    assert out.shape == dark.shape and out.dtype == np.uint8
    luma = lambda im: im.astype(float).mean(-1)  # noqa: E731
    contrast = lambda im: luma(im)[40:80, 60:100].mean() - luma(im)[:30].mean()  # noqa: E731
    assert contrast(out) > 1.5 * contrast(dark)
    assert paper(bright) is bright  # not dark: untouched
    assert RAW(dark) is dark
    with pytest.raises(ValueError, match="equalise"):
        Preprocessing(equalise="gamma")
    with pytest.raises(ValueError, match="mean_kernel"):
        Preprocessing(mean_kernel=-1)


# -- outputs ---------------------------------------------------------------------------------------------------
def test_grasp_edge_is_the_longest_side_and_depth_comes_from_the_box() -> None:
    wide, tall = Detection("a", 0.9, (10.0, 20.0, 50.0, 30.0)), Detection("b", 0.8, (10.0, 20.0, 20.0, 60.0))
    (p0, p1) = wide.grasp_edge()
    assert abs(p1[0] - p0[0]) == 40.0 and p0[1] == p1[1]
    assert tall.grasp_angle() == pytest.approx(np.pi / 2)
    depth = np.full((120, 160), 0.8)
    depth[20:30, 25:35] = 0.5  # the object, nearer than the desk
    assert depth_at_box(depth, wide.box) == pytest.approx(0.5)
    vector = detection_vector([tall, wide], "a", depth)
    assert vector.tolist() == pytest.approx([30.0, 25.0, 40.0, 10.0, 0.5, 1.0])
    assert not detection_vector([tall], "a", depth).any()


# -- weights files ---------------------------------------------------------------------------------------------
def test_weights_round_trip_and_clear_errors(tmp_path) -> None:
    torch.manual_seed(0)
    detector = Detector(SSD(small_spec()), Preprocessing(), {"note": "test"})
    path = detector.save(tmp_path / "detector.pt")
    loaded = load_detector(path)
    assert loaded.spec == detector.spec and loaded.preprocessing == detector.preprocessing
    frame = np.random.default_rng(0).integers(0, 255, (96, 128, 3), dtype=np.uint8)
    with torch.no_grad():
        image = torch.from_numpy(loaded.prepare(frame)).permute(2, 0, 1)[None].float() / 255
        a, b = detector.model(image), loaded.model(image)
    assert torch.allclose(a[1], b[1], atol=0.05)  # float16 storage
    missing = tmp_path / "nowhere.pt"
    with pytest.raises(FileNotFoundError, match=r"nowhere\.pt"):
        load_detector(missing)
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(path.read_bytes()[:500])
    with pytest.raises(ValueError, match=r"corrupt\.pt"):
        load_detector(corrupt)
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": 1}, foreign)
    with pytest.raises(ValueError, match=r"foreign\.pt.*format"):
        load_detector(foreign)


# -- data ------------------------------------------------------------------------------------------------------
def test_dataset_is_coco_and_reproducible(tmp_path) -> None:
    from pycocotools.coco import COCO

    from mobimanip.training.detector_data import write_dataset

    a = write_dataset(tmp_path / "a", 9, seed=3, pose_episodes=1, progress=False)
    b = write_dataset(tmp_path / "b", 9, seed=3, pose_episodes=1, progress=False)
    coco = COCO(str(a))
    assert len(coco.getImgIds()) == 9 and len(coco.getCatIds()) == 7
    assert {c["name"] for c in coco.loadCats(coco.getCatIds())} >= {"tennis_ball", "stick", "paper_cup"}
    assert {im["light"] for im in coco.loadImgs(coco.getImgIds())} == {"normal", "high", "dark"}
    for ann in coco.loadAnns(coco.getAnnIds()):
        x, y, w, h = ann["bbox"]
        assert x >= 0 and y >= 0 and x + w <= 160 and y + h <= 120 and ann["area"] >= 12
    assert json.loads(a.read_text()) == json.loads(b.read_text())
    assert (tmp_path / "a" / "images" / "000009.png").read_bytes() == (tmp_path / "b" / "images" /
                                                                      "000009.png").read_bytes()
    with pytest.raises(FileExistsError, match=r"annotations\.json"):
        write_dataset(tmp_path / "a", 2, progress=False)


# -- the detectors on rendered frames --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def desk_scenes():
    from mobimanip.envs.detection_scenes import DeskScenes
    from mobimanip.sim.robot import ARM_DESK_VIEW

    env = gym.make("mobimanip/TrackGrasp-v0", camera_size=(160, 120)).unwrapped
    env.reset(seed=0)
    scenes = DeskScenes(env, seed=7)
    yield scenes, ARM_DESK_VIEW
    scenes.close()
    env.close()


def one_object_frames(desk_scenes, light: str, seed: int = 2024, per_object: int = 1):
    """Per object: ``per_object`` fresh frames (seeds never used for training data) with it alone, standing,
    well in view (at least 100 px)."""
    scenes, arm_q = desk_scenes
    rng = np.random.default_rng(seed)
    frames = {}
    for name in scenes.objects:
        frames[name] = []
        for _ in range(20 * per_object):
            sample = scenes.sample(rng, arm_q, light=light, fallen_prob=0.0, max_distractors=0, objects=[name],
                                   view_window=(0.12, 0.12))
            if sample.annotations and sample.annotations[0].area >= 100:
                frames[name].append(sample)
                if len(frames[name]) == per_object:
                    break
        assert len(frames[name]) == per_object, f"{name}: too few frames with it in view"
    return frames


def _found(detector, sample, name: str) -> bool:
    boxes = [d.box for d in detector(sample.rgb) if d.name == name]
    return bool(boxes) and float(box_iou(torch.tensor(boxes), torch.tensor([sample.annotations[0].box])).max()) >= 0.5


@pytest.mark.skipif(not SHIPPED_WEIGHTS.is_file(), reason="the shipped detector weights are not trained yet")
@pytest.mark.parametrize("light", ["normal", "high"])
@pytest.mark.parametrize("weights", ["detector-ssd", "detector-ssd-pruned"])
def test_shipped_weights_find_each_object(desk_scenes, light: str, weights: str) -> None:
    """Each object, alone in 5 fresh frames, is found (right class, IoU >= 0.5) at the operating threshold in at
    least 3 of them, and 85 % of all. On development draws (seeds 1 and 2) every object was found in 3 to 5 of
    5 and 93 % overall: the validation-chosen threshold misses some small, faint ones (the glue seen end-on)."""
    detector = load_detector(weights)
    assert detector.classes == tuple(desk_scenes[0].objects)
    hits = {name: sum(_found(detector, s, name) for s in samples)
            for name, samples in one_object_frames(desk_scenes, light, per_object=5).items()}
    assert min(hits.values()) >= 3, f"{light} light: {hits}"
    assert sum(hits.values()) >= 0.85 * 5 * len(hits), f"{light} light: {hits}"


def test_a_centred_target_lies_where_the_camera_looks(desk_scenes) -> None:
    """With ``centred_prob=1`` the first object is always in view and near the image centre; placed uniformly
    it is often out of view or off centre."""
    scenes, arm_q = desk_scenes

    def offsets(centred_prob: float) -> list[float]:
        rng = np.random.default_rng(3)
        out = []
        for _ in range(12):
            sample = scenes.sample(rng, arm_q, light="normal", max_distractors=0, objects=["cube"],
                                   centred_prob=centred_prob, joint_noise=0.0)
            if not sample.annotations:
                out.append(math.inf)
                continue
            x0, y0, x1, y1 = sample.annotations[0].box
            out.append(math.hypot((x0 + x1) / 2 - 80, (y0 + y1) / 2 - 60))
        return out

    centred, uniform = offsets(1.0), offsets(0.0)
    assert max(centred) < 70 and np.median(centred) < np.median(uniform)


@pytest.mark.parametrize("light", ["normal", "high"])
def test_colour_baseline_finds_objects_in_good_light(desk_scenes, light: str) -> None:
    """A baseline: each object alone in 3 fresh frames, found (right class, IoU >= 0.5) in at least half of the
    21. Its held-out mAP@0.5 is 0.89 in normal light and 0.71 in high light, where the cube, the stick and the
    pale bottle wash out (docs/detector.md); one frame per object, as this test once had, was too few to tell."""
    from mobimanip.classical.detection.color import ColorContourDetector

    detector = ColorContourDetector.for_scenario(desk_scenes[0].env.scenario)
    frames = one_object_frames(desk_scenes, light, per_object=3)
    hits = sum(_found(detector, s, name) for name, samples in frames.items() for s in samples)
    assert hits >= 0.5 * 3 * len(frames), f"{light} light: {hits} of {3 * len(frames)}"


# -- in the env ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("detector", ["color", "learned"])
def test_env_detection_from_a_detector(detector: str, tmp_path) -> None:
    weights = None
    if detector == "learned" and not SHIPPED_WEIGHTS.is_file():
        torch.manual_seed(0)
        spec = DetectorSpec(classes=("yida_bottle", "yellow_glue", "tennis_ball", "cube", "water_bottle", "stick",
                                     "paper_cup"))
        weights = str(Detector(SSD(spec), Preprocessing()).save(tmp_path / "untrained.pt"))
    if detector == "learned" and weights is None:  # TrackGrasp-v1's own: the learned detector on 160x120 frames
        env = gym.make("mobimanip/TrackGrasp-v1", obs_mode="detection")
        assert env.unwrapped.detector_name == "learned" and env.unwrapped.camera.width == 160
    else:
        env = gym.make("mobimanip/TrackGrasp-v0", obs_mode="detection", detector=detector, detector_weights=weights)
    seen = 0
    for seed in range(100, 105):  # the start view: the target on the desk below the camera
        obs, info = env.reset(seed=seed)
        assert env.observation_space.contains(obs)
        for _ in range(3):
            obs, _, _, _, info = env.step(np.zeros(7, np.float32))
            assert env.observation_space.contains(obs)
        seen += bool(obs["detection"][5]) and info["target_visible"]
    if detector == "color" or weights is None:  # a trained detector finds the target in most start views
        assert seen >= 4
    env.close()


def test_env_rejects_unknown_detectors_and_missing_weights(tmp_path) -> None:
    with pytest.raises(ValueError, match=r"detector.*yolo"):
        gym.make("mobimanip/TrackGrasp-v0", obs_mode="detection", detector="yolo")
    with pytest.raises(FileNotFoundError, match=r"missing\.pt"):
        gym.make("mobimanip/TrackGrasp-v0", obs_mode="detection", detector="learned",
                 detector_weights=str(tmp_path / "missing.pt"))
    spec = DetectorSpec(classes=("tennis_ball",))
    other = str(Detector(SSD(spec), Preprocessing()).save(tmp_path / "other.pt"))
    with pytest.raises(ValueError, match="train a detector on this scenario"):
        gym.make("mobimanip/TrackGrasp-v0", obs_mode="detection", detector="learned", detector_weights=other)


def test_frames_of_another_aspect_are_letterboxed_and_boxes_mapped_back() -> None:
    detector = Detector(SSD(small_spec()), RAW)
    square = np.full((128, 128, 3), 200, np.uint8)
    prepared = detector.prepare(square)
    assert prepared.shape == (120, 160, 3)
    assert (prepared[:, :120] == 200).all() and (prepared[:, 120:] == 0).all()  # scaled 120/128, padded right
    assert detector.input_scale(square.shape) == pytest.approx(120 / 128)
    assert detector.input_scale((240, 320, 3)) == pytest.approx(0.5)


def test_detector_commands(tmp_path) -> None:
    from mobimanip.cli import main

    data = tmp_path / "data"
    assert main(["detector", "dataset", "--out", str(data), "--images", "6", "--seed", "5", "--quiet"]) == 0
    run = tmp_path / "run"
    assert main(["detector", "train", "--data", str(data), "--out", str(run), "--max-steps", "4",
                 "--batch-size", "2", "--quiet"]) == 0
    doc = json.loads((run / "train.json").read_text())
    assert doc["steps"] == 4 and (run / "detector.pt").is_file() and (run / "checkpoint.pt").is_file()
    assert 0.05 <= doc["val_f1_threshold"]["threshold"] <= 0.6 and doc["val_f1_threshold"]["operating"] == 0.3
    # resuming a finished run adds nothing; more steps continue from the checkpoint
    assert main(["detector", "train", "--resume", str(run), "--quiet"]) == 0
    assert json.loads((run / "train.json").read_text())["steps"] == 4
    assert main(["detector", "train", "--resume", str(run), "--max-steps", "6", "--quiet"]) == 0
    doc = json.loads((run / "train.json").read_text())
    assert doc["steps"] == 6 and doc["config"]["max_steps"] == 6
    assert main(["detector", "train", "--data", str(data), "--out", str(run), "--quiet"]) == 2  # a run is there
    tuned = tmp_path / "tuned"  # fine-tuning from weights records what they were trained on
    assert main(["detector", "train", "--data", str(data), "--out", str(tuned), "--init", str(run / "detector.pt"),
                 "--max-steps", "2", "--batch-size", "2", "--quiet"]) == 0
    assert json.loads((tuned / "train.json").read_text())["init"]["steps"] == \
        load_detector(run / "detector.pt").training["steps"] > 0
    out = tmp_path / "eval"
    assert main(["detector", "eval", "--data", str(data), "--weights", str(run / "detector.pt"), "--weights", "color",
                 "--out", str(out), "--quiet"]) == 0
    table = (out / "detector_eval.md").read_text()
    assert "color-contour" in table and "| run |" in table
    result = json.loads((out / "run.json").read_text())
    assert set(result["per_light"]) == {"normal", "high", "dark"} and result["latency_ms"]["threads"] == 1
    assert result["latency_measured_with"] == ["run", "color-contour"]  # timed in turns, in one run
    assert main(["detector", "eval", "--data", str(data), "--weights", str(tmp_path / "none.pt"), "--quiet",
                 "--out", str(out)]) == 2
    # shipping writes the card from the evaluation, and refuses an evaluation of other weights
    from mobimanip.training.detector_ship import ship_detector

    folder = ship_detector(run / "detector.pt", out / "run.json", "test-ssd", "a test machine", target=tmp_path / "m")
    card = (folder / "MODEL_CARD.md").read_text()
    assert f"mAP@0.5 {result['map50']:.3f}" in card and "6 renders of seed 5" in card and "a test machine" in card
    assert load_detector(folder / "detector.pt").classes == load_detector(run / "detector.pt").classes
    other = tmp_path / "other.pt"
    other.write_bytes((run / "detector.pt").read_bytes())
    with pytest.raises(ValueError, match="evaluates"):
        ship_detector(other, out / "run.json", "test-ssd", "a test machine", target=tmp_path / "m")
    assert main(["detector", "ship", "--weights", str(tmp_path / "none.pt"), "--eval", str(out / "run.json"),
                 "--name", "x"]) == 2


def test_interrupted_training_resumes_to_the_same_weights(tmp_path, monkeypatch) -> None:
    """Ctrl-C keeps a checkpoint; --resume from it ends where an uninterrupted run of the same budget ends."""
    from mobimanip.training import detector_train
    from mobimanip.training.detector_data import write_dataset

    data = tmp_path / "data"
    write_dataset(data, 6, seed=6, pose_episodes=1, progress=False)
    config = detector_train.DetectorTrainConfig(max_steps=6, max_minutes=None, batch_size=2, eval_every=100,
                                                checkpoint_every=100)
    detector_train.train_detector(data, tmp_path / "straight", config, progress=False)

    real_step, calls = detector_train.gradient_step, [0]

    def interrupted_step(*args, **kwargs):
        calls[0] += 1
        if calls[0] == 4:
            raise KeyboardInterrupt
        return real_step(*args, **kwargs)

    monkeypatch.setattr(detector_train, "gradient_step", interrupted_step)
    with pytest.raises(KeyboardInterrupt):
        detector_train.train_detector(data, tmp_path / "parts", config, progress=False)
    assert json.loads((tmp_path / "parts" / "train.json").read_text())["steps"] == 3
    monkeypatch.setattr(detector_train, "gradient_step", real_step)
    detector_train.train_detector(None, tmp_path / "parts", resume=True, progress=False)
    straight = torch.load(tmp_path / "straight" / "checkpoint.pt", weights_only=False)["model"]
    parts = torch.load(tmp_path / "parts" / "checkpoint.pt", weights_only=False)["model"]
    assert all(torch.equal(straight[k], parts[k]) for k in straight)


def test_flip_augmentation_moves_the_boxes_with_the_pixels(tmp_path) -> None:
    from mobimanip.training.detector_data import write_dataset
    from mobimanip.training.detector_train import FrameSet

    write_dataset(tmp_path / "d", 6, seed=8, pose_episodes=1, progress=False)
    frames = FrameSet(tmp_path / "d", RAW, progress=False)
    k = next(i for i in range(len(frames)) if len(frames.boxes[i]))
    frames.frames[k] = 0
    x0, y0, x1, y1 = (round(v) for v in frames.boxes[k][0].tolist())
    frames.frames[k, y0:y1, x0:x1] = 255  # the first box painted white, the rest black
    for seed in range(8):  # some draws flip, some do not: the box always covers the white pixels
        images, truth = frames.batch(np.array([k]), np.random.default_rng(seed))
        bx0, by0, bx1, by1 = (round(v) for v in truth[0][0][0].tolist())
        white = images[0, 0] > 0.5
        rows, cols = np.nonzero(white.numpy())
        assert (cols.min(), rows.min(), cols.max() + 1, rows.max() + 1) == (bx0, by0, bx1, by1)


def test_zoom_in_keeps_the_boxes_on_their_pixels() -> None:
    """A cropped and rescaled frame's boxes still cover the white block painted in the frame (to a pixel of
    interpolation); a box whose centre leaves the patch is dropped with its label."""
    from mobimanip.training.detector_train import zoom_in

    image = torch.zeros(3, 120, 160)
    image[:, 40:80, 50:110] = 1.0
    boxes = torch.tensor([[50.0, 40.0, 110.0, 80.0], [0.0, 0.0, 4.0, 4.0]])
    labels = torch.tensor([1, 2])
    kept_corner = 0
    for seed in range(20):
        patch, (out, out_labels) = zoom_in(image, boxes, labels, np.random.default_rng(seed))
        assert patch.shape == image.shape
        first = out[out_labels == 1]
        if len(first):
            rows, cols = np.nonzero((patch[0] > 0.5).numpy())
            assert np.allclose(first[0].numpy(), [cols.min(), rows.min(), cols.max() + 1, rows.max() + 1], atol=1.5)
        kept_corner += int((out_labels == 2).any())
    assert kept_corner < 20  # the corner box leaves most patches


def test_detectors_are_timed_in_turns_frame_by_frame() -> None:
    """Latency ratios come from one run: each frame goes to every detector, the first one rotating."""
    from mobimanip.training.detector_eval import interleaved_latency_ms

    class Frames:
        frames = np.arange(4).reshape(4, 1, 1, 1) * np.ones((4, 2, 2, 3))

        def __len__(self) -> int:
            return 4

    calls: list[tuple[str, int]] = []
    detectors = [lambda frame, n=n: calls.append((n, int(frame[0, 0, 0]))) for n in "abc"]
    ms = interleaved_latency_ms(detectors, Frames(), latency_frames=4)
    assert [len(m) for m in ms] == [4, 4, 4]  # after the 10 warm-up frames
    by_frame = [calls[3 * k: 3 * k + 3] for k in range(14)]
    assert all(sorted(n for n, _ in group) == ["a", "b", "c"] and len({f for _, f in group}) == 1 for group in by_frame)
    assert [group[0][0] for group in by_frame[:3]] == ["a", "b", "c"]


def test_pruning_refuses_a_folder_of_an_earlier_run_before_working(tmp_path) -> None:
    from mobimanip.training.detector_prune import prune_detector

    (tmp_path / "run" / "finetune").mkdir(parents=True)  # an interrupted run's final fine-tuning
    with pytest.raises(FileExistsError, match="holds a pruning run"):
        prune_detector(None, tmp_path / "no-data", tmp_path / "run")
