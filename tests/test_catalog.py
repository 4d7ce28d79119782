"""The object catalog: what types exist, their properties, and that each one spawns and stands up."""

from __future__ import annotations

import numpy as np
import pytest

from assistant.errors import UnknownObjectError
from assistant.scene.catalog import CATALOG, GRAMMAR_OBJECTS, get_object_type, object_types
from assistant.scene.world import TABLE_HEIGHT, TABLE_TOP_CENTER, TABLE_TOP_SIZE, World


def test_catalog_has_at_least_twenty_types_keyed_by_name():
    """At least 20 types, each stored under its own name, with a known builder shape."""
    from assistant.scene.assets import BUILDERS

    assert len(CATALOG) >= 20
    for name, otype in CATALOG.items():
        assert otype.name == name
        assert otype.shape in BUILDERS, name


def test_every_grammar_object_is_in_the_catalog_and_seen_in_training():
    """All 20 nameable objects are catalog types, none of them held out; the held-out ones are the others."""
    assert len(GRAMMAR_OBJECTS) == 20 and len(set(GRAMMAR_OBJECTS)) == 20
    assert set(GRAMMAR_OBJECTS) <= set(CATALOG)
    assert not any(CATALOG[name].held_out for name in GRAMMAR_OBJECTS)
    held_out = {t.name for t in object_types(held_out=True)}
    assert held_out == set(CATALOG) - set(GRAMMAR_OBJECTS)


def test_containers_and_supports():
    """At least 4 containers and 5 supports, so inside and on top have varied references."""
    assert sum(t.container for t in CATALOG.values()) >= 4
    assert sum(t.support for t in CATALOG.values()) >= 5
    seen = object_types(held_out=False)
    assert sum(t.container for t in seen) >= 3 and sum(t.support for t in seen) >= 3


def test_held_out_types_include_a_container_and_a_support():
    """The test split's unseen objects include at least one container and one support, and some graspable subjects."""
    held_out = object_types(held_out=True)
    assert held_out
    assert any(t.container for t in held_out)
    assert any(t.support for t in held_out)
    assert any(t.graspable for t in held_out)


def test_object_types_filters_and_keeps_the_catalog_order():
    """object_types() lists the catalog in order; held_out=True/False split it in two."""
    assert [t.name for t in object_types()] == list(CATALOG)
    seen, unseen = object_types(held_out=False), object_types(held_out=True)
    assert len(seen) + len(unseen) == len(CATALOG)
    assert {t.name for t in seen}.isdisjoint(t.name for t in unseen)


@pytest.mark.parametrize("name", list(CATALOG))
def test_sizes_and_properties_are_sane(name):
    """Sizes are positive and table-sized; containers have a positive interior; masses and colours are valid."""
    otype = CATALOG[name]
    assert all(0.0 < s < 0.5 for s in otype.size)
    assert otype.mass > 0
    assert otype.colors and all(len(c) == 4 and all(0.0 <= v <= 1.0 for v in c) for c in otype.colors)
    if otype.container:
        assert all(s > 0 for s in otype.interior_size)
        assert otype.interior_size[2] < otype.size[2]
    else:
        assert otype.interior_size == (0.0, 0.0, 0.0)
    if otype.shape == "mesh":
        assert otype.asset


def test_unknown_name_lists_the_known_names():
    """get_object_type of an unknown name raises UnknownObjectError listing every catalog name."""
    with pytest.raises(UnknownObjectError) as info:
        get_object_type("spoon", where="instruction")
    message = str(info.value)
    assert message.startswith("instruction: unknown object 'spoon'")
    assert all(name in message for name in CATALOG)
    assert info.value.exit_code == 2
    assert get_object_type("mug") is CATALOG["mug"]


def _grid_positions(spacing: float = 0.34) -> list[tuple[float, float]]:
    """Spots on the table top, far enough apart that no two catalog objects touch."""
    cx, cy = TABLE_TOP_CENTER
    sx, sy = TABLE_TOP_SIZE
    xs = np.arange(cx - sx / 2 + 0.16, cx + sx / 2 - 0.15, spacing)
    ys = np.arange(cy - sy / 2 + 0.16, cy + sy / 2 - 0.15, spacing)
    return [(float(x), float(y)) for x in xs for y in ys]


def test_every_type_spawns_and_settles_upright_on_its_own():
    """Each type, dropped alone on the table (well apart from the others), comes to rest upright where it was put."""
    names = list(CATALOG)
    spots = _grid_positions()
    for start in range(0, len(names), len(spots)):
        chunk = names[start:start + len(spots)]
        with World() as world:
            for name, spot in zip(chunk, spots):
                world.add_object(name, spot, yaw=0.4)
            assert world.settle(max_seconds=3.0).settled
            for name, spot in zip(chunk, spots):
                position, rotation = world.pose(name)
                assert rotation[2, 2] > 0.7, f"{name} fell over (up-axis z = {rotation[2, 2]:.2f})"
                assert np.linalg.norm(position[:2] - spot) < 0.03, f"{name} rolled away to {position[:2]}"
                assert position[2] > TABLE_HEIGHT, name
                assert world.overlapping(name, margin=0.005) == [], name


def test_scaled_type_multiplies_the_size_per_axis():
    """`scaled` is an instance of another size: same kind, walls kept, identity for unit factors."""
    tray = CATALOG["tray"]
    big = tray.scaled((1.2, 0.9, 1.5))
    assert big.size == pytest.approx((1.2 * tray.size[0], 0.9 * tray.size[1], 1.5 * tray.size[2]))
    assert (big.name, big.container, big.wall) == (tray.name, tray.container, tray.wall)
    assert tray.scaled((1.0, 1.0, 1.0)) is tray
    with pytest.raises(ValueError, match="positive"):
        tray.scaled((1.0, 0.0, 1.0))
