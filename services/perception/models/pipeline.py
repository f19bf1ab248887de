"""The per-frame pipeline: faces → tracks → face landmarks → body pose; on a cycle's final
frame also person masks, people found by their body alone, and objects. Models come from
the registries by name and load on first use; every model's time is recorded under its role
name.

Faces are searched on the whole frame and, in turn, on ``face_tiles_per_frame`` of the
frame's tiles (small faces; all tiles on a still image); pose is read for at most
``pose_per_frame`` people per frame, the least recently read first, so the cost of a frame
stays bounded as people are added. A 256 px tile reaches BlazeFace shrunk to 192 px, so a
face of 14–15 px (a person 4.5–5 m away at 640×480) arrives at about 11 px, the model's
limit, and often scores under its threshold: such faint small faces are looked at again on
a crop around them, twice as large, and kept when found there (``confirm_small``). On the
final frame, confirmed people whose face was missed in this frame
but seen within ``HOLD_S`` or within the last sweep of the tiles are kept at their last box
(their tile was not searched this frame), and large pieces of the person mask that no face claimed become
body-only people (``PersonObs.face`` None: seen from behind, the face cut off or too small),
their head estimated from the piece's top.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from common.geometry import PinholeCamera, backproject
from services.perception.models.base import (
    BodyPose,
    Box,
    FaceDetection,
    FaceLandmarks,
    ObjectDetection,
    Timings,
    box_iou,
    clip_box,
    mask_box,
)
from services.perception.models.faces import (
    FACE_DETECTORS,
    SMALL_FACE_MIN_SCORE,
    SMALL_FACE_PX,
    confirm_small,
    face_tiles,
    merge_faces,
)
from services.perception.models.hands import HAND_MODELS
from services.perception.models.landmarks import LANDMARK_MODELS
from services.perception.models.masks import (
    SEGMENTERS,
    body_pieces,
    clean,
    head_of,
    main_piece,
    split_person_mask,
    unclaimed,
)
from services.perception.models.objects import OBJECT_DETECTORS
from services.perception.models.pose import POSE_MODELS
from services.perception.tracker import Tracker

log = logging.getLogger(__name__)
PERSON_DEPTH_BAND_M = (
    0.15  # a person's mask pixel nearer than face depth minus this is not theirs (a torso is ~0.1 m deep)
)
BRIDGE_SCORE = 0.5  # confidence given to a face kept by the landmark model when the detector missed it
BODY_SCORE = 0.5  # confidence of a person found by their body alone
HOLD_S = 0.5  # a confirmed face missed in the final frame but seen this recently (or within a tile sweep) is kept
POSE_BOX_S = 0.5  # a person's last pose box stands in for their body box this long
WARM_PER_PERSON = 4  # per-person model instances made and run once at warm-up (a scene's first people take them)
BODY_PROBE_KEY = "_body"  # the pose model instance that looks for bodies without a face
TRACK_MIN_SCALE_PX = 32.0  # person tracks gate centre distance in box diagonals, at least this many pixels
ON_BODY_FACE_RATIO = 0.6  # a face on another person's upper body, narrower than this share of theirs, is on the clothes
SUPPORT_CLEARANCE_M = 0.025  # mask pixels this close to the table plane (or below it) are table, not person
BODY_MIN_EXTENT_M = 0.3  # a body-only piece spans at least this much (height or width) in 3-D


class ModelSettings(BaseModel):
    """Which model plays each role ('none' switches a role off) and their thresholds."""

    model_config = ConfigDict(extra="forbid")
    faces: str = Field(
        "mediapipe", description="face detector: mediapipe | haar", json_schema_extra={"flag": "--faces"}
    )
    face_range: int = Field(
        1,
        ge=0,
        le=1,
        description="mediapipe face range: 0 short (< 2 m), 1 full (< 5 m)",
        json_schema_extra={"choices": [0, 1]},
    )
    face_min_score: float = Field(0.5, ge=0, le=1, description="lowest face detection score, 0-1")
    landmarks: str = Field("mediapipe", description="face landmark model: mediapipe | none")
    pose: str = Field(
        "mediapipe", description="body pose model: mediapipe | none", json_schema_extra={"flag": "--pose"}
    )
    hands: str = Field(
        "mediapipe", description="hand shape model, run only on arms that may be pointing: mediapipe | none"
    )
    masks: str = Field(
        "mediapipe",
        description="person masks: mediapipe | none (people are then their boxes)",
        json_schema_extra={"flag": "--masks"},
    )
    mask_model: int = Field(
        2,
        ge=0,
        le=2,
        description="mediapipe person masks: 0 general (whole bodies, people turned away), 1 landscape (near faces), 2 both",
        json_schema_extra={"choices": [0, 1, 2]},
    )
    objects: str = Field(
        "depth", description="object detector: depth | onnx | none", json_schema_extra={"flag": "--objects"}
    )
    object_model: str | None = Field(
        None,
        description="ONNX detector file for objects: onnx",
        json_schema_extra={"flag": "--object-model", "metavar": "FILE"},
    )
    object_labels: str | None = Field(
        None,
        description="file of class names, one per line (unset: the model's metadata)",
        json_schema_extra={"metavar": "FILE"},
    )
    object_colour_split: bool = Field(
        True,
        description="depth objects: split a component that is things of different colours touching at the same"
        " distance (see services.perception.models.objects.colour_parts)",
    )
    max_people: int = Field(8, ge=1, description="most people tracked at once")
    person_max_age_s: float = Field(1.0, gt=0, description="occlusion a person track survives, in s")
    object_max_age_s: float = Field(
        3.5, gt=0, description="time an unseen object track survives (objects are seen once per cycle), in s"
    )
    face_tile_px: int = Field(
        256, ge=0, description="side of the square tiles searched for small faces, px (0: whole frame only)"
    )
    face_tiles_per_frame: int = Field(
        3, ge=0, description="tiles searched per frame, in turn (all of them on a still image)"
    )
    pose_per_frame: int = Field(
        3, ge=1, description="most people whose pose is read per frame, the least recently read first"
    )
    body_min_area: float = Field(
        0.03,
        ge=0,
        le=1,
        description="unclaimed mask piece taken as a body-only person, fraction of the frame (a third with a pose)",
    )
    body_max_age_s: float = Field(
        3.5, gt=0, description="time an unseen body-only person track survives (bodies are seen once per cycle), in s"
    )


@dataclass
class PersonObs:
    """One person in one frame: found by their face, or (``face`` None) by their body alone,
    with ``head`` then estimated from the pose or the top of their mask."""

    track_id: str
    face: FaceDetection | None
    landmarks: FaceLandmarks | None = None
    pose: BodyPose | None = None
    body_box: Box | None = None
    mask: np.ndarray | None = None
    head: Box | None = None  # body-only people: where the head is

    @property
    def head_box(self) -> Box:
        """The face box, else the estimated head box (else the top of the body box)."""
        if self.face is not None:
            return self.face.box
        if self.head is not None:
            return self.head
        b = self.body_box or (0.0, 0.0, 0.0, 0.0)
        side = 0.4 * (b[2] - b[0])
        cx = (b[0] + b[2]) / 2
        return cx - side / 2, b[1], cx + side / 2, b[1] + side

    @property
    def score(self) -> float:
        return self.face.score if self.face is not None else BODY_SCORE

    @property
    def box(self) -> Box:
        """The person's box: mask box, else body box, else face box."""
        if self.mask is not None:
            b = mask_box(self.mask)
            if b is not None:
                return b
        return self.body_box or self.head_box


@dataclass
class ObjectObs:
    track_id: str
    detection: ObjectDetection


@dataclass
class FrameAnalysis:
    """What the models saw in one frame; stamps are sensor time (ns)."""

    stamp_ns: int
    index: int
    width: int
    height: int
    people: list[PersonObs] = field(default_factory=list)
    objects: list[ObjectObs] = field(default_factory=list)
    timings: Timings = field(default_factory=Timings)
    final: bool = False


def _make(registry: dict, role: str, name: str, **kwargs):
    if name == "none":
        return None
    try:
        factory = registry[name]
    except KeyError:
        from common.errors import ConfigError

        raise ConfigError(f"perception.{role}: unknown model {name!r}; known: {sorted(registry) + ['none']}") from None
    return factory(**kwargs)


def body_box_from_face(face: Box, width: int, height: int) -> Box:
    """A rough upper-body box under a face (used when no pose is available)."""
    fw, fh = face[2] - face[0], face[3] - face[1]
    cx = (face[0] + face[2]) / 2
    return clip_box((cx - 1.6 * fw, face[1] - 0.3 * fh, cx + 1.6 * fw, face[3] + 4.0 * fh), width, height)


def on_a_body(face: Box, owner: Box, width: int, height: int) -> bool:
    """Whether ``face`` lies on the upper body of the person whose face is ``owner`` (below their
    face, inside the body under it) and is much smaller than theirs. A real face seen there is
    in front of that person, nearer the camera, so about as large as theirs or larger (heads
    differ by less than the ratio from a small child up); a much smaller one is a print or a
    fold on the clothes that the detector took for a face."""
    if face[2] - face[0] >= ON_BODY_FACE_RATIO * (owner[2] - owner[0]):
        return False
    cx, cy = (face[0] + face[2]) / 2, (face[1] + face[3]) / 2
    body = body_box_from_face(owner, width, height)
    return face[1] >= owner[3] and body[0] <= cx <= body[2] and cy <= body[3]


class FramePipeline:
    """Runs the models on frames and keeps the person and object trackers."""

    def __init__(self, settings: ModelSettings | None = None):
        self.settings = s = settings or ModelSettings()
        self.faces = _make(FACE_DETECTORS, "faces", s.faces, min_score=s.face_min_score, model_selection=s.face_range)
        if self.faces is None:
            from common.errors import ConfigError

            raise ConfigError("perception.faces: a face detector is required (mediapipe or haar)")
        # the tiles' detector also reports small faces under the usual score; they count only
        # after a closer look by ``faces`` (``confirm_small``)
        low = min(s.face_min_score, SMALL_FACE_MIN_SCORE)
        self.tile_faces = (
            _make(FACE_DETECTORS, "faces", s.faces, min_score=low, model_selection=s.face_range)
            if low < s.face_min_score
            else None
        )
        self.landmarks = _make(LANDMARK_MODELS, "landmarks", s.landmarks, max_faces=s.max_people)
        self.pose = _make(POSE_MODELS, "pose", s.pose, max_people=s.max_people)
        self.hands = _make(HAND_MODELS, "hands", s.hands) if self.pose is not None else None
        self.masks = _make(SEGMENTERS, "masks", s.masks, model_selection=s.mask_model)
        self.objects = _make(
            OBJECT_DETECTORS,
            "objects",
            s.objects,
            model_path=s.object_model,
            labels=s.object_labels,
            colour_split=s.object_colour_split,
        )
        self.people_tracker = Tracker("P", max_age_s=s.person_max_age_s, min_hits=2, min_scale_px=TRACK_MIN_SCALE_PX)
        self._tile_turn = 0
        self._first_frame = True  # the first frame of a scene searches every tile (a single image, a cold start)
        self._frames = 0  # frames analysed by ``people`` in this scene
        self._sweep = 1  # frames one sweep of the tiles takes
        self.object_tracker = Tracker("O", max_age_s=s.object_max_age_s, min_hits=1, min_iou=0.2, max_centre_dist=0.5)

    # ------------------------------------------------------------------ every sampled frame
    def people(self, rgb: np.ndarray, stamp_ns: int, index: int = 0, still: bool = False) -> FrameAnalysis:
        """Faces, tracks, landmarks and pose of one frame (``still``: a still image, every
        face tile searched at once, as on the first frame of a scene)."""
        h, w = rgb.shape[:2]
        result = FrameAnalysis(stamp_ns, index, w, h)
        with result.timings.measure("faces"):
            faces = self._faces(rgb, still)
        bridged = self._bridge(rgb, faces, stamp_ns, result.timings)
        faces += [face for face, _ in bridged]
        faces = self._off_bodies(faces, stamp_ns, w, h)
        ids = self.people_tracker.update([f.box for f in faces], stamp_ns)
        result.people = [PersonObs(tid, face) for face, tid in zip(faces, ids)]
        self._frames += 1
        for person in result.people:
            track = self.people_tracker.tracks[person.track_id]
            track.data["body"], track.max_age_s = False, None
            track.data["frame"] = self._frames
            track.data["score"] = person.score
        known = {id(face): lm for face, lm in bridged}
        if self.landmarks is not None:
            with result.timings.measure("landmarks"):
                for person in result.people:
                    person.landmarks = known.get(id(person.face)) or self.landmarks.landmarks(
                        rgb, person.track_id, person.head_box
                    )
                self.landmarks.forget(set(self.people_tracker.tracks))
        if self.pose is not None:
            with result.timings.measure("pose"):
                self._poses(rgb, result.people, stamp_ns, len(result.people) if still else self.settings.pose_per_frame)
                self.pose.forget(set(self.people_tracker.tracks) | {BODY_PROBE_KEY})
        if self.hands is not None:
            self.hands_for(rgb, result)
        for person in result.people:
            person.body_box = self._body_box(person, stamp_ns, w, h)
            self.people_tracker.tracks[person.track_id].data["body_box"] = person.body_box
        return result

    def _off_bodies(self, faces: list[FaceDetection], stamp_ns: int, width: int, height: int) -> list[FaceDetection]:
        """``faces`` without those on another person's upper body (``on_a_body``): the owners are
        this frame's faces and the faces of tracks seen within ``HOLD_S`` (an owner's face missed
        in one frame still counts)."""
        recent = [
            t.box
            for t in self.people_tracker.tracks.values()
            if not t.data.get("body") and (stamp_ns - t.last_seen_ns) / 1e9 <= HOLD_S
        ]
        owners = [f.box for f in faces] + recent
        kept = [f for f in faces if not any(on_a_body(f.box, o, width, height) for o in owners)]
        if len(kept) < len(faces):
            log.debug("%d face(s) on another person's body dropped", len(faces) - len(kept))
        return kept

    def _faces(self, rgb: np.ndarray, still: bool) -> list[FaceDetection]:
        """Faces of the whole frame and of this frame's turn of tiles, merged, best first, at
        most ``max_people``."""
        h, w = rgb.shape[:2]
        faces = list(self.faces.detect(rgb))
        search = getattr(self.faces, "detect_tiles", None)  # a detector may not search tiles
        tiles = face_tiles(w, h, self.settings.face_tile_px) if search is not None else []
        n = len(tiles) if still or self._first_frame else min(len(tiles), self.settings.face_tiles_per_frame)
        self._first_frame = False
        per = min(len(tiles), self.settings.face_tiles_per_frame)
        self._sweep = -(-len(tiles) // per) if per else 1
        if n:
            turn = [tiles[(self._tile_turn + k) % len(tiles)] for k in range(n)]
            self._tile_turn = (self._tile_turn + n) % len(tiles)
            found = (self.tile_faces or self.faces).detect_tiles(rgb, turn)  # type: ignore[attr-defined]
            threshold = self.settings.face_min_score
            faces += [f for f in found if f.score >= threshold]
            faint = [f for f in found if f.score < threshold and f.box[2] - f.box[0] < SMALL_FACE_PX]
            faces += confirm_small(self.faces, rgb, faint, self.settings.face_tile_px)
        faces = merge_faces(faces)
        if len(faces) <= self.settings.max_people:
            return faces
        # more faces than people kept: those of live tracks first (ids and per-person models
        # stay with them instead of changing hands each frame), then the best scores
        boxes = [t.box for t in self.people_tracker.tracks.values()]
        tracked = [any(box_iou(f.box, b) > 0.3 for b in boxes) for f in faces]
        order = sorted(range(len(faces)), key=lambda i: (not tracked[i], i))
        return [faces[i] for i in order[: self.settings.max_people]]

    def _poses(self, rgb: np.ndarray, people: list[PersonObs], stamp_ns: int, budget: int) -> None:
        """Pose of at most ``budget`` people, those whose pose is oldest first."""
        tracks = self.people_tracker.tracks
        order = sorted(people, key=lambda p: tracks[p.track_id].data.get("pose_ns", -1))
        for person in order[:budget]:
            others = [p.head_box for p in people if p is not person]
            person.pose = self.pose.estimate(rgb, person.track_id, person.head_box, others)
            data = tracks[person.track_id].data
            data["pose_ns"] = stamp_ns
            if person.pose is not None and (pose_box := person.pose.box()) is not None:
                data["pose_box"] = (_union(pose_box, person.head_box), stamp_ns)

    def hands_for(self, rgb: np.ndarray, result: FrameAnalysis, which=None) -> None:  # noqa: ANN001
        """Hand shape of the arms that look like pointing: by default those straight out in the
        image (not while arms hang, rest, wave or hold something); ``which(arm)`` picks others
        (the cycle asks again for arms that point in 3-D once a frame's depth is in)."""
        if self.hands is None:
            return
        which = which or (lambda arm: arm.extended and not arm.low and arm.hand is None)
        arms = [(p.pose, arm) for p in result.people if p.pose is not None for arm in p.pose.arms if which(arm)]
        if arms:
            with result.timings.measure("hands"):
                for pose, arm in arms:
                    arm.hand = self.hands.read(rgb, arm, pose.points, pose.visibility)

    def _body_box(self, person: PersonObs, stamp_ns: int, width: int, height: int) -> Box:
        """Pose box joined with the head, else the last pose box if recent, else one under the face."""
        pose_box = person.pose.box() if person.pose is not None else None
        if pose_box:
            return _union(pose_box, person.head_box)
        last = self.people_tracker.tracks[person.track_id].data.get("pose_box")
        if last is not None and (stamp_ns - last[1]) / 1e9 <= POSE_BOX_S:
            return last[0]
        return body_box_from_face(person.head_box, width, height)

    def _bridge(
        self, rgb: np.ndarray, faces: list[FaceDetection], stamp_ns: int, timings: Timings
    ) -> list[tuple[FaceDetection, FaceLandmarks]]:
        """Faces the detector missed this frame, found by the landmark model at a confirmed
        track's last box (small or cut-off faces make the detector flicker; the mesh on a
        close-up crop keeps them). Score ``BRIDGE_SCORE``; the mesh's extent is the box."""
        if self.landmarks is None:
            return []
        out = []
        with timings.measure("bridge"):
            for track in list(self.people_tracker.tracks.values()):
                if track.hits < self.people_tracker.min_hits or track.age_s(stamp_ns) > self.settings.person_max_age_s:
                    continue
                if track.data.get("body"):
                    continue  # found by the body alone: no face to keep
                if (
                    any(box_iou(track.box, f.box) > 0.2 for f in faces)
                    or len(faces) + len(out) >= self.settings.max_people
                ):
                    continue
                lm = self.landmarks.landmarks(rgb, track.id, track.box)
                if lm is None:
                    continue
                w = track.box[2] - track.box[0]
                x0, y0, x1, y1 = lm.box
                cx, cy = (x0 + x1) / 2, (y0 + y1) / 2 + 0.05 * (y1 - y0)  # the detector's box sits a little lower
                half = max(0.5 * max(x1 - x0, y1 - y0), 0.3 * w)
                out.append((FaceDetection((cx - half, cy - half, cx + half, cy + half), BRIDGE_SCORE), lm))
        return out

    # ------------------------------------------------------------------ the final frame of a cycle
    def finish(
        self, result: FrameAnalysis, rgb: np.ndarray, depth_m: np.ndarray | None, camera: PinholeCamera
    ) -> FrameAnalysis:
        """Add person masks and objects to a frame already analysed by ``people``."""
        h, w = rgb.shape[:2]
        self._hold(result)
        if self.masks is not None:
            with result.timings.measure("masks"):
                people_mask = self.masks.mask(rgb)
                split = split_person_mask(
                    people_mask, [p.head_box for p in result.people], [p.body_box for p in result.people]
                )
                plane = getattr(self.objects, "last_plane", None)  # the table, from the last cycle
                leftover = trim_by_plane(unclaimed(people_mask, split), depth_m, camera, plane)
            with result.timings.measure("bodies"):
                bodies = self._bodies(result, rgb, leftover, depth_m, camera)
            result.people += bodies
            split += [b.mask for b in bodies]
            with result.timings.measure("masks"):
                for person, mask in zip(result.people, split):
                    trimmed = trim_by_plane(trim_by_depth(mask, depth_m, person), depth_m, camera, plane)
                    person.mask = main_piece(clean(trimmed), person.head_box) if trimmed.any() else trimmed
        exclude = people_exclusion(result.people, depth_m, (h, w))
        detections: list[ObjectDetection] = []
        if self.objects is not None:
            with result.timings.measure("objects"):
                detections = self.objects.detect(rgb, depth_m, camera, exclude)
        ids = self.object_tracker.update([d.box for d in detections], result.stamp_ns, [d.label for d in detections])
        result.objects = [ObjectObs(tid, det) for tid, det in zip(ids, detections)]
        result.final = True
        return result

    def _hold(self, result: FrameAnalysis) -> None:
        """Confirmed face tracks missed in this frame but seen within ``HOLD_S`` or within the
        last sweep of the tiles stay, at their last box (a small face is found only when its
        tile's turn comes, and some faces lie in a single tile); no landmarks or pose."""
        tracker = self.people_tracker
        present = {p.track_id for p in result.people}
        for track in sorted(tracker.tracks.values(), key=lambda t: t.first_seen_ns):
            if len(result.people) >= self.settings.max_people:
                break
            if track.id in present or track.data.get("body") or track.hits < tracker.min_hits:
                continue
            if track.first_seen_ns > result.stamp_ns:
                continue
            in_sweep = self._frames - int(track.data.get("frame", -(10**9))) < self._sweep
            if abs(track.age_s(result.stamp_ns)) > HOLD_S and not in_sweep:
                continue
            face = FaceDetection(track.box, float(track.data.get("score", BRIDGE_SCORE)))
            result.people.append(PersonObs(track.id, face, body_box=track.data.get("body_box")))

    def _bodies(
        self,
        result: FrameAnalysis,
        rgb: np.ndarray,
        leftover: np.ndarray,
        depth_m: np.ndarray | None,
        camera: PinholeCamera,
    ) -> list[PersonObs]:
        """Body-only people: pieces of the person mask that no face claimed, person-sized in
        3-D where depth tells (``person_sized``: a vase near the camera fills as much of the
        frame as a body, and the pose model has found a body on one), at least
        ``body_min_area`` of the frame (down to a third of it when the pose model finds a body
        there: a cup or a chair the segmenter takes for a person is small and has no pose),
        each with a head estimated at its top, tracked by that head box (so the track carries
        on when the face shows again) and kept ``body_max_age_s``."""
        h, w = leftover.shape
        room = self.settings.max_people - len(result.people)
        area = self.settings.body_min_area * h * w
        if room <= 0 or area <= 0 or not leftover.any():
            return []
        found = []
        probes = 0
        for piece in body_pieces(leftover, int(area / 3), int(0.12 * h)):
            if not person_sized(piece, depth_m, camera):
                continue  # no pose probe spent on it
            head = head_of(piece)
            pose = None
            if self.pose is not None and probes < self.settings.pose_per_frame:
                probes += 1
                others = [p.head_box for p in result.people]
                pose = self.pose.estimate(rgb, BODY_PROBE_KEY, head, others)
            if pose is not None or np.count_nonzero(piece) >= area:
                found.append((piece, head, pose))
            if len(found) >= room:
                break
        if not found:
            return []
        present = {p.track_id for p in result.people}
        ids = self.people_tracker.update([head for _, head, _ in found], result.stamp_ns, exclude=present)
        bodies = []
        for (piece, head, pose), tid in zip(found, ids):
            track = self.people_tracker.tracks[tid]
            track.data["body"], track.max_age_s = True, self.settings.body_max_age_s
            person = PersonObs(tid, None, pose=pose, head=head, mask=piece, body_box=mask_box(piece))
            pose_box = pose.box() if pose is not None else None
            if pose_box is not None and person.body_box is not None:
                person.body_box = _union(pose_box, person.body_box)
            track.data["body_box"] = person.body_box
            bodies.append(person)
        return bodies

    def reset(self) -> None:
        """Start a new scene: no tracks, the face mesh's tracking state released (the pose and
        the hands run per frame and keep no state; their graphs stay loaded)."""
        s = self.settings
        self.people_tracker = Tracker("P", max_age_s=s.person_max_age_s, min_hits=2, min_scale_px=TRACK_MIN_SCALE_PX)
        self.object_tracker = Tracker("O", max_age_s=s.object_max_age_s, min_hits=1, min_iou=0.2, max_centre_dist=0.5)
        self._tile_turn = 0
        self._first_frame = True  # the first frame of a scene searches every tile (a single image, a cold start)
        self._frames = 0
        if self.landmarks is not None:
            self.landmarks.forget(set())

    def warm_up(self, width: int = 640, height: int = 480) -> None:
        """Load every model now (the first call of a mediapipe graph is slow), leaving no state."""
        from common.geometry import PinholeCamera

        grey = np.full((height, width, 3), 127, dtype=np.uint8)
        self.faces.detect(grey)
        if self.tile_faces is not None:
            self.tile_faces.detect(grey[:256, :256])
        box = (width * 0.4, height * 0.2, width * 0.6, height * 0.45)
        for model in (self.landmarks, self.pose):
            if model is None:
                continue
            if hasattr(model, "prime"):  # a model per person: fresh ones ready for a scene's first people
                model.prime(min(WARM_PER_PERSON, self.settings.max_people), grey[: height // 2, : width // 2])
            elif model is self.landmarks:
                model.landmarks(grey, "_warm", box)
                model.forget(set())
            else:
                model.estimate(grey, "_warm", box)
                model.forget(set())
        if self.hands is not None:
            from services.perception.models.base import Arm

            arm = Arm(
                "left", np.array([300.0, 200.0]), np.array([340.0, 210.0]), np.array([380.0, 220.0]), True, False, 60.0
            )
            self.hands.read(grey, arm, np.zeros((33, 2)), np.zeros(33))
        if self.masks is not None:
            self.masks.mask(grey)
        if self.objects is not None:
            depth = np.full((height, width), np.nan, dtype=np.float32)
            self.objects.detect(grey, depth, PinholeCamera(width, height, 500.0, 500.0, width / 2, height / 2), None)

    def close(self) -> None:
        for model in (self.faces, self.tile_faces, self.landmarks, self.pose, self.hands, self.masks, self.objects):
            if model is not None and hasattr(model, "close"):
                model.close()


def trim_by_depth(mask: np.ndarray, depth_m: np.ndarray | None, person: PersonObs) -> np.ndarray:
    """A person's mask without the pixels well in front of their face (an object standing
    or held between them and the camera is not part of them)."""
    from services.perception.anchors import face_region, robust_depth

    if depth_m is None:
        return mask
    z, _ = robust_depth(depth_m, face_region(mask.shape, person.head_box, mask))
    if z is None:
        return mask
    with np.errstate(invalid="ignore"):
        return mask & ~(depth_m < z - PERSON_DEPTH_BAND_M)


def trim_by_plane(mask: np.ndarray, depth_m: np.ndarray | None, camera: PinholeCamera, plane) -> np.ndarray:  # noqa: ANN001
    """A person's mask without the pixels on or below the support plane (the table top and
    the table's front: the segmenter often takes a table in front of a person for their body)."""
    if depth_m is None or plane is None or not mask.any():
        return mask
    v, u = np.nonzero(mask & np.isfinite(depth_m))
    z = depth_m[v, u].astype(np.float64)
    cam = np.stack([(u - camera.cx) * z / camera.fx, (v - camera.cy) * z / camera.fy, z], axis=-1)
    T = camera.T_base_cam
    height = (cam @ T[:3, :3].T + T[:3, 3]) @ plane.normal - plane.offset
    out = mask.copy()
    low = height < SUPPORT_CLEARANCE_M
    out[v[low], u[low]] = False
    return out


def person_sized(piece: np.ndarray, depth_m: np.ndarray | None, camera: PinholeCamera) -> bool:
    """Whether a mask piece spans at least ``BODY_MIN_EXTENT_M`` up or across in 3-D (5th to 95th
    percentile of its pixels with depth, in the optical frame); True when depth cannot tell
    (none, or too few valid pixels)."""
    if depth_m is None:
        return True
    v, u = np.nonzero(piece & np.isfinite(depth_m))
    if len(v) < 50:
        return True
    points = backproject(u, v, depth_m[v, u], camera.fx, camera.fy, camera.cx, camera.cy)
    extent = np.percentile(points[:, :2], 95, axis=0) - np.percentile(points[:, :2], 5, axis=0)
    return float(extent.max()) >= BODY_MIN_EXTENT_M


def people_exclusion(people: list[PersonObs], depth_m: np.ndarray | None, shape: tuple[int, int]) -> np.ndarray | None:
    """Pixels that belong to people, left out of object segmentation (their masks, or their
    boxes trimmed by depth when no mask model runs)."""
    if not people:
        return None
    out = np.zeros(shape, dtype=bool)
    for person in people:
        mask = person.mask
        if mask is None:
            mask = np.zeros(shape, dtype=bool)
            x0, y0, x1, y1 = (int(v) for v in person.box)
            mask[y0:y1, x0:x1] = True
            mask = trim_by_depth(mask, depth_m, person)
        out |= mask
    return out


def _union(a: Box, b: Box) -> Box:
    return min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3])
