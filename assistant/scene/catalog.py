"""The object catalog: every object type the world can spawn, with its size and properties.

One `ObjectType` per household item. Its `shape` says how `assistant.scene.assets` builds it
(a procedural compound of primitives, or a mesh from pybullet_data scaled to `size`); `size` is
the full extent (x, y, z) in metres of the object's upright bounding box at yaw 0.

The catalog holds 30 types, as many as the objects the paper's study participants chose from.
The 20 types a person can name (`GRAMMAR_OBJECTS`) are seen in training; the 10 others are held
out: only the test split uses them, as the paper's test set used unseen objects.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from assistant.errors import UnknownObjectError

GRAMMAR_OBJECTS: tuple[str, ...] = (
    "mug", "box", "tray", "bowl", "basket", "plate", "duck", "teddy bear", "ball", "cube",
    "can", "bottle", "block", "brick", "domino", "ring", "bunny", "book", "apple", "sponge",
)
"""The object types a person can name; the speech grammar covers exactly these."""

RGBA = tuple[float, float, float, float]


@dataclass(frozen=True)
class ObjectType:
    """One kind of household object and what the robot may do with it."""

    name: str
    shape: str
    """Builder in `assets.BUILDERS`: box, cylinder, sphere, open_box, round_container, bottle, mesh."""
    size: tuple[float, float, float]
    """Full extent (x, y, z) in metres, upright, at yaw 0."""
    container: bool = False
    """Things can go inside (it has an interior below a rim)."""
    support: bool = False
    """Things can stand on its flat top."""
    graspable: bool = False
    """A parallel gripper can hold it from above (it may be the subject of a place)."""
    colors: tuple[RGBA, ...] = ((0.8, 0.8, 0.8, 1.0),)
    """Palette an instance draws its colour from."""
    asset: str = ""
    """pybullet_data-relative file for `mesh` shapes (URDF or OBJ)."""
    wall: float = 0.008
    """Wall and floor thickness of containers, metres."""
    mass: float = 0.2
    held_out: bool = False
    """Only the test split uses it (unseen in training)."""
    params: dict[str, float] = field(default_factory=dict)
    """Shape-specific extras (e.g. bottle neck ratio, mug handle)."""

    def scaled(self, factors: tuple[float, float, float]) -> "ObjectType":
        """This type at another size, `size` multiplied per axis (walls keep their thickness).

        The dataset generator's size jitter draws instances this way, so that an object's size
        stops telling its kind (a tray from a board, a pot from a box).
        """
        if any(not f > 0 for f in factors):
            raise ValueError(f"scale factors must be positive, got {factors}")
        if tuple(factors) == (1.0, 1.0, 1.0):
            return self
        return replace(self, size=tuple(float(s * f) for s, f in zip(self.size, factors)))

    @property
    def interior_size(self) -> tuple[float, float, float]:
        """Full extent of a container's free interior box (x, y, depth); zeros for non-containers.

        For round containers it is the square inscribed in the inner rim, so every point of the
        box really is inside the container.
        """
        if not self.container:
            return (0.0, 0.0, 0.0)
        x, y, z = self.size
        shrink = 1 / math.sqrt(2) if self.shape == "round_container" else 1.0
        return ((x - 2 * self.wall) * shrink, (y - 2 * self.wall) * shrink, z - self.wall)


def _palette(*hex_colors: str) -> tuple[RGBA, ...]:
    def one(h: str) -> RGBA:
        h = h.lstrip("#")
        return (int(h[0:2], 16) / 255, int(h[2:4], 16) / 255, int(h[4:6], 16) / 255, 1.0)

    return tuple(one(h) for h in hex_colors)


_WOOD = _palette("#b08050", "#8c5a32", "#c8a070", "#6e4a2a")
_BRIGHT = _palette("#d62828", "#1d70c8", "#2a9d4a", "#f4c20d", "#ef7d21", "#8a3fc4")
_PASTEL = _palette("#f2a6a6", "#a6c8f2", "#b8e6b0", "#f5e29a", "#e0c0f0", "#f0f0f0")
_CERAMIC = _palette("#f4f4f0", "#e8d9c0", "#3a5a8c", "#9c2f2f", "#2f6f5a")
_METAL = _palette("#b8bcc2", "#8d939a", "#c9a227", "#a83232")
SPECULAR_FINISHES: tuple[RGBA, ...] = _METAL[:3]
"""The bare-metal finishes (steel, dark steel, brass): shiny, so a structured-light depth sensor loses
part of them (`assistant.scene.sensing.specular_bodies`); the red is painted."""

CATALOG: dict[str, ObjectType] = {
    t.name: t
    for t in (
        # --- the 20 nameable types (train and val) ---------------------------------------
        ObjectType("mug", "round_container", (0.08, 0.08, 0.09), container=True, graspable=True,
                   colors=_CERAMIC, wall=0.007, mass=0.25, params={"handle": 1.0}),
        ObjectType("box", "box", (0.18, 0.14, 0.10), support=True,
                   colors=_palette("#c49a6c", "#a47c48", "#d9c29c", "#5c7fa3"), mass=0.4),
        ObjectType("tray", "open_box", (0.30, 0.22, 0.035), container=True, colors=_WOOD + _METAL[:2],
                   wall=0.008, mass=0.5),
        ObjectType("bowl", "round_container", (0.17, 0.17, 0.07), container=True,
                   colors=_CERAMIC + _PASTEL[:2], wall=0.008, mass=0.4),
        ObjectType("basket", "open_box", (0.24, 0.18, 0.10), container=True,
                   colors=_palette("#a07840", "#c8a060", "#705030", "#d04040"), wall=0.01, mass=0.5),
        ObjectType("plate", "cylinder", (0.22, 0.22, 0.015), support=True, colors=_CERAMIC, mass=0.3),
        ObjectType("duck", "mesh", (0.07, 0.07, 0.06), graspable=True, asset="duck_vhacd.urdf",
                   colors=_palette("#f4c20d", "#f5d742", "#ef7d21")),
        ObjectType("teddy bear", "mesh", (0.08, 0.10, 0.07), graspable=True, asset="teddy_vhacd.urdf",
                   colors=_palette("#8c5a32", "#c8a070", "#f0f0f0", "#d08080")),
        ObjectType("ball", "sphere", (0.06, 0.06, 0.06), graspable=True, colors=_BRIGHT, mass=0.1),
        ObjectType("cube", "box", (0.05, 0.05, 0.05), graspable=True, colors=_BRIGHT, mass=0.1),
        ObjectType("can", "cylinder", (0.066, 0.066, 0.12), graspable=True, colors=_METAL + _BRIGHT[:3],
                   mass=0.3),
        ObjectType("bottle", "bottle", (0.07, 0.07, 0.20), graspable=True,
                   colors=_palette("#2a9d4a", "#1d70c8", "#e8e8e8", "#8a5a20"), mass=0.3,
                   params={"neck_ratio": 0.35, "neck_width": 0.4}),
        ObjectType("block", "box", (0.10, 0.07, 0.05), support=True, graspable=True, colors=_WOOD + _BRIGHT[:2],
                   mass=0.2),
        ObjectType("brick", "box", (0.20, 0.10, 0.06), support=True,
                   colors=_palette("#a0402a", "#8c3a28", "#b85a3a"), mass=0.6),
        ObjectType("domino", "mesh", (0.025, 0.05, 0.012), graspable=True, asset="domino/domino.urdf",
                   colors=_palette("#f0f0f0", "#202020"), mass=0.05, params={"lay_flat": 1.0}),
        ObjectType("ring", "mesh", (0.07, 0.07, 0.02), graspable=True, asset="torus/torus_textured.obj",
                   colors=_BRIGHT, mass=0.05, params={"lay_flat": 1.0}),
        ObjectType("bunny", "mesh", (0.08, 0.07, 0.08), graspable=True, asset="bunny.obj",
                   colors=_PASTEL + _palette("#c0c0c0"), mass=0.15),
        ObjectType("book", "box", (0.22, 0.16, 0.03), support=True,
                   colors=_palette("#1d3c78", "#7a1d1d", "#1d5a3a", "#d9b45a", "#303030"), mass=0.5),
        ObjectType("apple", "sphere", (0.075, 0.075, 0.075), graspable=True,
                   colors=_palette("#c81e1e", "#7cb82f", "#e0b020"), mass=0.15),
        ObjectType("sponge", "box", (0.09, 0.06, 0.03), graspable=True,
                   colors=_palette("#f5d742", "#7cb82f", "#ef7d21", "#4a90d9"), mass=0.03),
        # --- held out: only the test split sees these (unseen objects) -------------------
        ObjectType("bin", "open_box", (0.26, 0.20, 0.12), container=True, held_out=True,
                   colors=_palette("#404040", "#2f6f5a", "#3a5a8c"), wall=0.01, mass=0.6),
        ObjectType("pot", "round_container", (0.20, 0.20, 0.10), container=True, held_out=True,
                   colors=_METAL, wall=0.008, mass=0.6),
        ObjectType("crate", "open_box", (0.22, 0.22, 0.09), container=True, held_out=True,
                   colors=_WOOD, wall=0.012, mass=0.5),
        ObjectType("board", "box", (0.30, 0.20, 0.02), support=True, held_out=True, colors=_WOOD, mass=0.5),
        ObjectType("tablet", "box", (0.20, 0.14, 0.012), support=True, held_out=True,
                   colors=_palette("#202020", "#c0c0c0", "#f0f0f0"), mass=0.4),
        ObjectType("lego", "mesh", (0.05, 0.05, 0.04), graspable=True, held_out=True, asset="lego/lego.urdf",
                   colors=_BRIGHT, mass=0.05),
        ObjectType("jenga", "mesh", (0.075, 0.025, 0.015), graspable=True, held_out=True,
                   asset="jenga/jenga.urdf", colors=_WOOD, mass=0.05),
        ObjectType("football", "sphere", (0.08, 0.08, 0.08), graspable=True, held_out=True,
                   colors=_palette("#f0f0f0", "#202020", "#f4c20d"), mass=0.1),
        ObjectType("jar", "cylinder", (0.08, 0.08, 0.11), graspable=True, held_out=True,
                   colors=_palette("#e8d9c0", "#c0d8e8", "#9c2f2f"), mass=0.3),
        ObjectType("pyramid", "pyramid", (0.07, 0.07, 0.06), graspable=True, held_out=True,
                   colors=_BRIGHT, mass=0.1),
    )
}


def get_object_type(name: str, where: str = "") -> ObjectType:
    """The catalog entry for `name`, or an error that lists the known names."""
    try:
        return CATALOG[name]
    except KeyError:
        raise UnknownObjectError(name, list(CATALOG), where) from None


def object_types(*, held_out: bool | None = None) -> list[ObjectType]:
    """Catalog entries in a fixed order; `held_out` filters to the test-only or the seen types."""
    return [t for t in CATALOG.values() if held_out is None or t.held_out == held_out]
