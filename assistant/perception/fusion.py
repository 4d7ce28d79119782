"""Two looks at one table: the footprint of an object that stayed put, narrowed by what both frames saw.

    known = fuse(earlier.scene, now.scene, touched={"sponge"})

A footprint from one frame is conservative (`scene_model`): it reaches behind what the camera
saw, by the shadow of each visible point and, where a nearer object cuts the outline, by up to
`PerceptionSettings.occluded_depth` behind that object. Each frame's footprint contains the
object, so where the object has not moved, the intersection of the two contains it too, and is
no larger than either. This is what a robot that works at one table for a while knows: the mug
it saw whole before it put the sponge in front of it does not grow behind the sponge.

An object is taken to have stayed put only when the two frames agree on it: what each frame saw
of it (its seen footprint) lies inside the other frame's footprint, within `tolerance`, and its
top is at the same height. An object the robot touched since the earlier look (`touched`: the
one it moved, and every object of that class, since an instruction names a class and the
camera resolves which one) is taken from the new frame alone, as is any object seen in only one
of the frames. Only footprints are narrowed; the rest of each object (its points, its top, its
interior) is the new frame's.

An object the earlier look saw and the new frame does not (a flat domino behind the ball just
set down in front of it) is kept, marked `remembered`, when the new frame is what a hidden
object would give: at its pixels (the camera stands still between a session's looks) the new
depth shows something nearer the camera, or nothing, and almost nowhere the table or anything
else behind where it was (`MAX_SEEN_THROUGH`). Where the new frame sees past its place, it is
gone and is forgotten; an object of a touched class is never kept this way (the arm may have
moved it). A remembered object offers no surface to set things on: its top pixels and the
pixels of its interior are dropped, since the new frame shows the occluder there.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import replace

import numpy as np

from assistant.perception.polygons import intersect_convex, points_in_polygon_by, polygon_area
from assistant.perception.scene_model import PerceivedObject, PerceivedScene

TOLERANCE = 0.005
"""How far (metres) a seen point may lie outside the other frame's footprint for the object to count as unmoved:
the depth noise at a border and a nudge too small to matter to the hand."""
TOP_TOLERANCE = 0.01
"""How far (metres) the top may differ between the frames for the object to count as unmoved."""
MIN_KEPT = 0.5
"""An intersection smaller than this fraction of the new footprint is not trusted (the frames disagree): the new
frame's footprint is kept."""
HIDDEN_MARGIN = 0.02
"""How much nearer (metres along the ray) the new frame's surface must be at a remembered object's pixel to count as
standing in front of it, and how much farther to count as seen past it: beyond depth noise."""
MAX_SEEN_THROUGH = 0.1
"""The largest fraction of a hidden object's earlier pixels at which the new frame may see past where it was, for
it to be kept (`hidden_in`)."""
MIN_HIDDEN = 0.5
"""The smallest fraction of those pixels at which the new frame must show something nearer, or no depth, for it to
be kept: an object the detector merely missed, with nothing in front of it, is not remembered."""


def stayed_put(earlier: PerceivedObject, now: PerceivedObject, tolerance: float = TOLERANCE) -> bool:
    """Do both frames agree that this object has not moved (see the module docstring)?"""
    if len(earlier.footprint) < 3 or len(now.footprint) < 3 or abs(earlier.top_z - now.top_z) > TOP_TOLERANCE:
        return False
    for seen, other in ((now.seen_footprint, earlier.footprint), (earlier.seen_footprint, now.footprint)):
        if len(seen) and float(np.min(points_in_polygon_by(np.asarray(seen, float), other))) < -tolerance:
            return False
    return True


def hidden_in(now: PerceivedScene, earlier_scene: PerceivedScene, obj: PerceivedObject,
              margin: float = HIDDEN_MARGIN, max_seen_through: float = MAX_SEEN_THROUGH) -> bool:
    """Is `obj` (from the earlier look) out of the new frame's sight rather than gone (see the module docstring)?"""
    pixels = np.asarray(obj.pixels, np.int64)
    flat = now.points.reshape(-1, 3)
    if not len(pixels) or len(pixels) != len(obj.points) or int(pixels.max()) >= len(flat):
        return False
    was = np.linalg.norm(np.asarray(obj.points, float) - earlier_scene.camera_position, axis=1)
    new_points = flat[pixels]
    seen = np.isfinite(new_points).all(axis=1)
    is_now = np.full(len(pixels), np.nan)
    is_now[seen] = np.linalg.norm(new_points[seen] - now.camera_position, axis=1)
    seen_through = seen & (is_now > was + margin)
    in_front = seen & (is_now < was - margin)
    return bool(seen_through.mean() <= max_seen_through and (in_front | ~seen).mean() >= MIN_HIDDEN)


def remembered(obj: PerceivedObject) -> PerceivedObject:
    """`obj` kept from an earlier look: marked, with no surface to set things on (see the module docstring)."""
    interior = obj.interior
    if interior is not None:
        interior = replace(interior, pixels=np.zeros(0, np.int64))
    return replace(obj, remembered=True, top_pixels=np.zeros(0, np.int64), interior=interior)


def fuse(earlier: PerceivedScene, now: PerceivedScene, touched: Collection[str] = (),
         tolerance: float = TOLERANCE) -> PerceivedScene:
    """`now`, with the footprint of every object that stayed put since `earlier` narrowed to what both allow."""
    if earlier.source != "perceived" or now.source != "perceived":
        return now

    def kind(name: str) -> str:
        obj = now.objects.get(name) or earlier.objects.get(name)
        return obj.type_name if obj is not None else name

    touched_kinds = {kind(name) for name in touched}
    objects = dict(now.objects)
    for name, seen_now in now.objects.items():
        seen_before = earlier.objects.get(name)
        if seen_before is None or seen_now.type_name in touched_kinds:
            continue
        if not stayed_put(seen_before, seen_now, tolerance):
            continue
        narrowed = intersect_convex(seen_before.footprint, seen_now.footprint)
        if len(narrowed) < 3 or abs(polygon_area(narrowed)) < MIN_KEPT * abs(polygon_area(seen_now.footprint)):
            continue
        objects[name] = replace(seen_now, footprint=narrowed)
    for name, seen_before in earlier.objects.items():
        if name in objects or seen_before.type_name in touched_kinds:
            continue
        if hidden_in(now, earlier, seen_before):
            objects[name] = remembered(seen_before)
    return replace(now, objects=objects)
