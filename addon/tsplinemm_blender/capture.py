"""ARKit capture playback: a Live Link Face CSV (the app's export) onto a face's shape keys as
keyframes at the scene's frame rate.

The file: a header row `Timecode,BlendShapeCount,EyeBlinkLeft,...,TongueOut,HeadYaw,HeadPitch,
HeadRoll,LeftEyeYaw,LeftEyePitch,LeftEyeRoll,RightEyeYaw,RightEyePitch,RightEyeRoll`, then one row
per captured frame. Timecodes are HH:MM:SS:FF or HH:MM:SS:FF.fff (FF.fff: the frame, with its
fraction, at the capture's frame rate); rotations are in radians.

Blend-shape columns may be spelt in any naming style (EyeBlinkLeft, eyeBlinkLeft, eyeBlink_L;
case-sensitive per style) and drive every key of the face that makes the same shape (key_names.py):
ARKit's BrowInnerUp drives both ICT halves, ICT halves drive ARKit's browInnerUp with their mean.
The first row lands on `start_frame`; later rows at start + (t - t0) * scene fps (fractional frames
kept). Existing keyframes of a driven key inside the capture's frame range are replaced, those
outside it kept. Head rotation (optional) goes onto the face object's rotation. Eye rotations
(default on) turn the eyes: each eye's yaw and pitch become the weights of its eyeLook* keys that
turn the model's eyeball by that much (head.eye_look_turns; yaw > 0 toward the face's left, pitch
> 0 downward, ARKit's face-anchor axes; roll is not a gaze), so the head's eyeballs and the lids
follow the captured gaze and the eyeLook* columns are not used; turns beyond a key's range stop at
weight 1. The rotations are also kept as keyframed custom properties of the face (LeftEyeYaw, ...)
for a rig of one's own.

Nothing is changed before the whole file is read and checked: a malformed file raises
CaptureError (one line naming the file, the line and what is wrong)."""
import csv
import math
import re

import bpy
import numpy as np
from mathutils import Matrix

from . import head, key_names, model_cache
from .model_cache import FaceError

TIMECODE, COUNTS = "Timecode", ("BlendShapeCount", "BlendshapeCount")
HEAD = ("HeadYaw", "HeadPitch", "HeadRoll")
EYES = ("LeftEyeYaw", "LeftEyePitch", "LeftEyeRoll", "RightEyeYaw", "RightEyePitch", "RightEyeRoll")
SIDES = ("Left", "Right")
_TIMECODE = re.compile(r"^(\d+):(\d{1,2}):(\d{1,2})[:;](\d+(?:\.\d+)?)$")


class CaptureError(ValueError):
    """A capture file that cannot be played back (the message is one line)."""


class Capture:
    """A capture as read: times (n,) in seconds from its first row, and each column's values."""

    def __init__(self, path, times, columns):
        self.path, self.times, self.columns = path, times, columns


def _seconds(text, fps, where):
    match = _TIMECODE.match(text.strip())
    if match is None:
        raise CaptureError(f"{where}: timecode '{text}' is not HH:MM:SS:FF or HH:MM:SS:FF.fff")
    hours, minutes, seconds, frames = int(match[1]), int(match[2]), int(match[3]), float(match[4])
    if minutes > 59 or seconds > 59 or frames >= fps:
        raise CaptureError(f"{where}: timecode '{text}' is out of range (frame {frames:g} of a {fps:g} fps "
                           "capture: set the Capture Frame Rate)")
    return hours * 3600 + minutes * 60 + seconds + frames / fps


def read_live_link_csv(path, capture_fps=60.0):
    """Reads and checks a Live Link Face CSV (module doc). Raises CaptureError."""
    if not capture_fps > 0:
        raise CaptureError(f"the capture frame rate must be positive (got {capture_fps})")
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:
            rows = list(csv.reader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise CaptureError(f"cannot read '{path}': {e}") from None
    rows = [(number, row) for number, row in enumerate(rows, 1) if any(cell.strip() for cell in row)]
    if not rows:
        raise CaptureError(f"'{path}' is empty")
    header = [cell.strip() for cell in rows[0][1]]
    if TIMECODE not in header:
        raise CaptureError(f"'{path}' has no {TIMECODE} column: not a Live Link Face CSV")
    repeated = sorted({name for name in header if header.count(name) > 1})
    if repeated or "" in header:
        raise CaptureError(f"'{path}' line 1: " + (f"column '{repeated[0]}' appears twice" if repeated
                                                   else "a column has no name"))
    if len(rows) < 2:
        raise CaptureError(f"'{path}' has a header but no rows of data")
    values = np.empty((len(rows) - 1, len(header)))
    times = np.empty(len(rows) - 1)
    time_column = header.index(TIMECODE)
    for k, (number, row) in enumerate(rows[1:]):
        where = f"'{path}' line {number}"
        if len(row) != len(header):
            raise CaptureError(f"{where}: {len(row)} values for {len(header)} columns")
        times[k] = _seconds(row[time_column], capture_fps, where)
        if k and times[k] < times[k - 1]:
            raise CaptureError(f"{where}: timecode '{row[time_column]}' is before the row above it")
        for c, cell in enumerate(row):
            if c == time_column:
                continue
            try:
                values[k, c] = float(cell)
            except ValueError:
                values[k, c] = math.nan
            if not math.isfinite(values[k, c]):
                raise CaptureError(f"{where}, column '{header[c]}': '{cell.strip()}' is not a number")
    columns = {name: values[:, c] for c, name in enumerate(header) if name != TIMECODE}
    return Capture(path, times - times[0], columns)


def match_columns(capture, key_blocks):
    """{key name: [columns driving it]}, blend-shape columns no key makes, and columns that are
    neither a blend shape nor a rotation (unknown)."""
    keys = [b.name for b in key_blocks]
    drives, missing, unknown = {}, [], []
    for column in capture.columns:
        if column in (*COUNTS, *HEAD, *EYES):
            continue
        if key_names.shape_of(column) == ("", frozenset()):
            unknown.append(column)
            continue
        targets = [k for k in keys if key_names.same_shape(column, k)]
        if not targets:
            missing.append(column)
        for k in targets:
            drives.setdefault(k, []).append(column)
    return drives, missing, unknown


def replace_keyframes(action, data_path, frames, values, group="", index=0):
    """Sets an fcurve's keyframes inside [frames[0], frames[-1]] to (frames, values), linear;
    keyframes outside that range stay."""
    old = action.fcurves.find(data_path, index=index)
    kept = np.empty((0, 2), np.float32)
    if old is not None:
        co = np.empty(len(old.keyframe_points) * 2, np.float32)
        old.keyframe_points.foreach_get("co", co)
        co = co.reshape(-1, 2)
        kept = co[(co[:, 0] < frames[0] - 1e-4) | (co[:, 0] > frames[-1] + 1e-4)]
        action.fcurves.remove(old)
    curve = action.fcurves.new(data_path, index=index, action_group=group)
    points = np.vstack([kept, np.column_stack([frames, values]).astype(np.float32)])
    points = points[np.argsort(points[:, 0], kind="stable")]
    curve.keyframe_points.add(len(points))
    curve.keyframe_points.foreach_set("co", points.ravel())
    curve.keyframe_points.foreach_set("interpolation", np.full(len(points), 1, np.int32))  # LINEAR
    curve.update()


def action_of(id_block, name):
    """id_block's action, made (named `name`) when it has none."""
    if id_block.animation_data is None:
        id_block.animation_data_create()
    if id_block.animation_data.action is None:
        id_block.animation_data.action = bpy.data.actions.new(name)
    return id_block.animation_data.action


def _head_eulers(face, capture):
    """The face's rotation per row: its rotation now, turned by yaw (about the face's up axis,
    model +Y), pitch (about its left-right axis, +X) and roll (about its forward axis, +Z)."""
    base = face.matrix_basis.to_3x3().normalized()
    mode = face.rotation_mode if face.rotation_mode in {"XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"} else "XYZ"
    yaw, pitch, roll = (capture.columns[name] for name in HEAD)
    out, previous = [], face.rotation_euler.copy()
    for y, p, r in zip(yaw, pitch, roll):
        turn = (Matrix.Rotation(y, 3, "Y") @ Matrix.Rotation(p, 3, "X") @ Matrix.Rotation(r, 3, "Z"))
        euler = (base @ turn).to_euler(mode, previous)
        out.append(tuple(euler))
        previous = euler
    return np.array(out), mode


def gaze_weights(turns, yaw, pitch):
    """{eyeLook key: (n,) weights in [0, 1]} that turn one eye by (yaw, pitch) per row (radians),
    from turns = {key: (yaw, pitch) of the key at 1} (head.eye_look_turns) of that eye's keys: each
    key turns about one axis (its larger component), in one direction."""
    out = {}
    for name, (key_yaw, key_pitch) in turns.items():
        turn, wanted = (key_yaw, yaw) if abs(key_yaw) >= abs(key_pitch) else (key_pitch, pitch)
        # A key blends the eyeball's vertices linearly toward the turned ones, so weight w turns
        # it by atan2(w sin θ, 1 - w + w cos θ); solved for w (exact about one axis).
        t = np.tan(np.clip(wanted / np.sign(turn), 0.0, abs(turn)))
        out[name] = np.clip(t / (np.sin(abs(turn)) + t * (1.0 - np.cos(abs(turn)))), 0.0, 1.0)
    return out


def _eye_turns(face):
    """head.eye_look_turns of the face's model, {} when the model is missing or has no eyeballs."""
    try:
        return head.eye_look_turns(model_cache.get_model(model_cache.model_path_of(face)))
    except FaceError:
        return {}


def _gaze_drives(face, capture, blocks):
    """{face key: (rotation columns, values)} for the eyeLook keys the eye rotations set, per eye
    whose yaw and pitch columns the capture has."""
    turns = _eye_turns(face)
    out = {}
    for side in SIDES:
        columns = (f"{side}EyeYaw", f"{side}EyePitch")
        mine = {name: turns[name] for name in head.EYE_LOOKS[side] if name in turns}
        if not mine or not all(c in capture.columns for c in columns):
            continue
        for name, values in gaze_weights(mine, *(capture.columns[c] for c in columns)).items():
            for block in blocks:
                if key_names.same_shape(name, block.name):
                    out[block.name] = (list(columns), values)
    return out


def import_live_link_csv(face, path, capture_fps=60.0, start_frame=None, head_rotation=False, eye_rotation=True,
                         scene=None):
    """Plays a Live Link Face CSV back on the face's shape keys (module doc): read_live_link_csv,
    then play_capture. Raises CaptureError, with nothing changed."""
    return play_capture(face, read_live_link_csv(path, capture_fps), start_frame, head_rotation, eye_rotation, scene)


def play_capture(face, capture, start_frame=None, head_rotation=False, eye_rotation=True, scene=None):
    """Plays a Capture (read_live_link_csv's, or one made of fitted weights) on the face's shape
    keys. Returns a dict: frames (rows), first_frame, last_frame, keys (key -> columns driving it),
    missing (blend-shape columns the face has no key for), superseded (eyeLook* columns the eye
    rotations replace), unknown (columns of no known meaning), head (whether it was keyed) and
    eyes ("rotation": the eyeLook* keys from the eye rotations, "properties": the rotations only
    kept as custom properties, the model having no eyeballs, or ""). scene: whose frame rate and
    current frame (start_frame None) count (default: the context's). Raises CaptureError, with
    nothing changed."""
    scene = scene or bpy.context.scene
    path = capture.path
    keys = face.data.shape_keys
    if keys is None or len(keys.key_blocks) < 2:
        raise CaptureError(f"'{face.name}' has no shape keys: press Export Shape Keys first")
    blocks = [b for b in keys.key_blocks if b != keys.reference_key]
    drives, missing, unknown = match_columns(capture, blocks)
    if not drives:
        raise CaptureError(f"none of the blend-shape columns of '{path}' names a shape key of '{face.name}'")
    if head_rotation and not all(name in capture.columns for name in HEAD):
        raise CaptureError(f"'{path}' has no {', '.join(HEAD)} columns for the head rotation")
    fps = scene.render.fps / scene.render.fps_base
    start = scene.frame_current if start_frame is None else start_frame
    frames = start + capture.times * fps
    values = {name: np.mean([capture.columns[c] for c in columns], axis=0) for name, columns in drives.items()}
    eyes = eye_rotation and any(name in capture.columns for name in EYES)
    gaze = _gaze_drives(face, capture, blocks) if eyes else {}
    superseded = sorted({c for name in gaze for c in drives.get(name, ())})
    for name, (columns, weights) in gaze.items():
        drives[name], values[name] = columns, weights
    action = action_of(keys, f"{face.name}_capture")
    for name, curve in values.items():
        replace_keyframes(action, keys.key_blocks[name].path_from_id("value"), frames, curve)
    if head_rotation or eyes:
        object_action = action_of(face, f"{face.name}_capture_head")
        if head_rotation:
            eulers, mode = _head_eulers(face, capture)
            face.rotation_mode = mode
            for axis in range(3):
                replace_keyframes(object_action, "rotation_euler", frames, eulers[:, axis], "Head", axis)
        if eyes:
            for name in EYES:
                if name in capture.columns:
                    face[name] = float(capture.columns[name][0])
                    replace_keyframes(object_action, f'["{name}"]', frames, capture.columns[name], "Eyes")
    return {"frames": len(frames), "first_frame": float(frames[0]), "last_frame": float(frames[-1]),
            "keys": drives, "missing": missing, "superseded": superseded, "unknown": unknown,
            "head": bool(head_rotation), "eyes": ("rotation" if gaze else "properties") if eyes else ""}
