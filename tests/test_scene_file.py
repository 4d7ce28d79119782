"""Scene files: the JSON format round-trips, every malformed field fails with a message naming it."""

from __future__ import annotations

import json

import pytest

from assistant.errors import AssistantError, SceneFileError, UnknownObjectError, UsageError
from assistant.relation import Relation
from assistant.scene.camera import CameraSettings, Viewpoint, named_viewpoints
from assistant.scene.catalog import CATALOG
from assistant.scene.relations import ViewerFrame, judge
from assistant.scene.scene_file import (SCENE_FORMAT, PlacedObject, SceneSpec, check_robot_clearance, load_scene,
                                        parse_scene, save_scene)
from assistant.scene.surfaces import Lighting
from assistant.scene.world import TABLE_HEIGHT


def scene(**overrides) -> dict:
    """A valid scene document; keyword arguments replace top-level fields."""
    data = {
        "format": SCENE_FORMAT,
        "objects": [
            {"name": "book", "position": [0.50, 0.10], "yaw": 0.3},
            {"name": "duck", "position": [0.50, 0.10], "color": [1.0, 0.8, 0.1]},
            {"name": "bowl", "position": [0.45, -0.15]},
        ],
        "viewpoint": "oblique",
        "tablecloth": "oak",
    }
    data.update(overrides)
    return data


def with_object(**fields) -> dict:
    """A valid scene whose first object has `fields` replaced."""
    data = scene()
    data["objects"][0] = {**data["objects"][0], **fields}
    return data


def error_of(data, where: str = "scene.json") -> AssistantError:
    with pytest.raises(AssistantError) as info:
        parse_scene(data, where=where)
    return info.value


def test_parse_reads_the_documented_example():
    """The module docstring's example parses into the objects, viewpoint and tablecloth it names."""
    spec = parse_scene(scene(held="mug"))
    assert [o.name for o in spec.objects] == ["book", "duck", "bowl"]
    assert spec.objects[0] == PlacedObject("book", (0.5, 0.1), 0.3)
    assert spec.objects[1].color == (1.0, 0.8, 0.1, 1.0)  # RGB gets alpha 1
    assert spec.viewpoint == named_viewpoints(TABLE_HEIGHT)["oblique"]
    assert spec.tablecloth == "oak"
    assert spec.lighting == Lighting()
    assert spec.held == "mug"


def test_defaults_for_optional_fields():
    """Without viewpoint, tablecloth and lighting a scene is seen from 'oblique' on a white cloth in default light."""
    spec = parse_scene({"objects": [{"name": "cube", "position": [0.5, 0.0]}]})
    assert spec.viewpoint.name == "oblique" and spec.tablecloth == "white" and spec.lighting == Lighting()
    assert spec.objects[0] == PlacedObject("cube", (0.5, 0.0), 0.0, None, None)
    assert spec.held is None


def test_save_then_load_gives_an_equal_spec(tmp_path):
    """save_scene / load_scene round-trip a spec with every optional field to an equal SceneSpec."""
    spec = SceneSpec(
        objects=(
            PlacedObject("book", (0.5, 0.1), 0.3),
            PlacedObject("duck", (0.5, 0.1), -1.25, color=(1.0, 0.8, 0.1, 1.0), z=0.7),
            PlacedObject("bowl", (0.45, -0.15)),
        ),
        viewpoint=Viewpoint("custom", (0.5, 0.05, TABLE_HEIGHT), 0.9, 12.0, 48.0, fov=50.0),
        tablecloth="red checker",
        lighting=Lighting(direction=(0.1, 0.2, 1.0), color=(1.0, 0.9, 0.8), ambient=0.5, diffuse=0.4,
                          specular=0.1, shadow=False),
        held="mug",
        floor=(0.3, 0.35, 0.4, 1.0),
    )
    path = tmp_path / "scene.json"
    save_scene(spec, path)
    assert load_scene(path) == spec
    assert json.loads(path.read_text())["format"] == SCENE_FORMAT
    # and a named viewpoint survives the round trip too
    named = SceneSpec(spec.objects, named_viewpoints(TABLE_HEIGHT)["top_down"])
    save_scene(named, path)
    assert load_scene(path) == named


@pytest.mark.parametrize("cls", [SceneFileError, UnknownObjectError, UsageError])
def test_scene_errors_are_usage_errors_with_exit_code_2(cls):
    """Every scene-file error is a UsageError, which the CLI maps to exit code 2."""
    assert issubclass(cls, UsageError) and issubclass(cls, AssistantError)
    assert cls.exit_code == 2


def test_unknown_object_name_lists_the_known_ones():
    """An unknown object name is an UnknownObjectError naming the field and listing every catalog name."""
    error = error_of(with_object(name="spoon"))
    assert isinstance(error, UnknownObjectError)
    message = str(error)
    assert "scene.json: objects[0].name" in message and "'spoon'" in message
    assert all(name in message for name in CATALOG)
    assert error.name == "spoon" and set(error.known) == set(CATALOG)


def test_malformed_json_names_the_line(tmp_path):
    """A file that is not JSON fails with the file name, the line and the column of the problem."""
    path = tmp_path / "broken.json"
    path.write_text('{\n  "objects": [\n    {"name": "cube", "position": [0.5, 0.0]},,\n  ]\n}\n')
    with pytest.raises(SceneFileError) as info:
        load_scene(path)
    message = str(info.value)
    assert str(path) in message and "not valid JSON" in message and "line 3" in message


def test_missing_file_is_a_scene_file_error(tmp_path):
    """A path that does not exist is a SceneFileError saying so, not a FileNotFoundError traceback."""
    with pytest.raises(SceneFileError, match="does not exist"):
        load_scene(tmp_path / "nope.json")


@pytest.mark.parametrize("objects", [None, [], "cube", {"name": "cube"}])
def test_missing_or_empty_objects(objects):
    """A scene without a non-empty 'objects' list says the field must be a non-empty list."""
    data = scene()
    if objects is None:
        del data["objects"]
    else:
        data["objects"] = objects
    error = error_of(data)
    assert isinstance(error, SceneFileError)
    assert "'objects'" in str(error) and "non-empty list" in str(error)


def test_a_scene_that_is_not_an_object():
    """A JSON list (or number) at the top level is rejected with a message naming the 'objects' list."""
    assert "'objects'" in str(error_of([{"name": "cube"}]))


@pytest.mark.parametrize("position, words", [
    ([0.5], "position must be [x, y]"),
    ([0.5, 0.1, 0.2], "position must be [x, y]"),
    ("0.5, 0.1", "position must be [x, y]"),
    (["a", 0.1], "position must be a number"),
    ([True, 0.1], "position must be a number"),
])
def test_bad_position(position, words):
    """A position that is not two numbers names objects[i].position and the expected form."""
    error = error_of(with_object(position=position))
    assert isinstance(error, SceneFileError)
    assert "objects[0].position" in str(error) and words in str(error)


def test_missing_position():
    """An object without a position names objects[i].position."""
    data = scene()
    del data["objects"][2]["position"]
    assert "objects[2].position" in str(error_of(data))


@pytest.mark.parametrize("position", [[2.0, 0.0], [0.5, -0.9], [-0.5, 0.0]])
def test_off_table_position(position):
    """A position outside the table top says it is off the table and gives the table's x and y ranges."""
    message = str(error_of(with_object(position=position)))
    assert "objects[0].position" in message and "off the table" in message
    assert "x -0.10..1.00" in message and "y -0.75..0.75" in message


def test_a_type_may_appear_several_times_each_instance_with_an_id():
    """Two books without ids are numbered in file order; given ids are kept and written back; the rest keep their names."""
    data = scene()
    data["objects"].append({"name": "book", "position": [0.6, -0.2]})
    spec = parse_scene(data)
    assert [o.key for o in spec.objects] == ["book_1", "duck", "bowl", "book_2"]
    data["objects"][0]["id"] = "blue_book"
    spec = parse_scene(data)
    assert [o.key for o in spec.objects] == ["blue_book", "duck", "bowl", "book_1"]
    assert parse_scene(json.loads(json.dumps(spec.to_json()))) == spec


@pytest.mark.parametrize("ids, words", [
    (["same", "same"], "objects[0] and objects[3] are both 'same'"),
    (["Red Mug", None], "lower-case letters"),
    (["bowl", None], "another object type"),
    (["book_2", None], None),
])
def test_bad_object_ids_are_refused_naming_the_object(ids, words):
    """An id given twice, one that is not a plain lower-case word, or another type's name, is refused by name."""
    data = scene()
    data["objects"].append({"name": "book", "position": [0.6, -0.2]})
    for index, object_id in zip((0, 3), ids):
        if object_id is not None:
            data["objects"][index]["id"] = object_id
    if words is None:  # a numbered id skips the one taken
        assert [o.key for o in parse_scene(data).objects] == ["book_2", "duck", "bowl", "book_1"]
        return
    message = str(error_of(data))
    assert words in message


def test_a_scene_with_two_mugs_builds_both_under_their_ids():
    """The world knows each instance by its id, with the catalog type on its handle."""
    data = scene()
    data["objects"] = [{"name": "mug", "id": "red_mug", "position": [0.45, -0.15], "color": [0.8, 0.1, 0.1]},
                       {"name": "mug", "id": "blue_mug", "position": [0.45, 0.15], "color": [0.1, 0.2, 0.8]}]
    with parse_scene(data).build() as world:
        assert set(world.objects) == {"red_mug", "blue_mug"}
        assert {h.otype.name for h in world.objects.values()} == {"mug"}
        assert world.pose("red_mug")[0][1] < 0 < world.pose("blue_mug")[0][1]


def test_bad_viewpoint_name_lists_the_named_ones():
    """An unknown viewpoint name names the field and lists oblique, high, top_down."""
    message = str(error_of(scene(viewpoint="bird")))
    assert "'viewpoint'" in message and "'bird'" in message
    assert all(name in message for name in ("oblique", "high", "top_down"))


def test_malformed_viewpoint_object():
    """A viewpoint object missing its fields names the field and what it needs."""
    message = str(error_of(scene(viewpoint={"target": [0.5, 0, 0.6]})))
    assert "'viewpoint'" in message and "distance" in message
    assert "'viewpoint'" in str(error_of(scene(viewpoint=3)))


def test_custom_viewpoint_object():
    """A viewpoint given as target/distance/azimuth/elevation is read as a custom viewpoint."""
    spec = parse_scene(scene(viewpoint={"target": [0.5, 0.0, 0.625], "distance": 1.0, "azimuth": 10, "elevation": 45}))
    assert spec.viewpoint == Viewpoint("custom", (0.5, 0.0, 0.625), 1.0, 10.0, 45.0)


def test_unknown_tablecloth_lists_the_known_ones():
    """An unknown tablecloth names the field and lists the known tablecloths."""
    message = str(error_of(scene(tablecloth="lace")))
    assert "'tablecloth'" in message and "'lace'" in message and "white" in message and "red checker" in message


def test_held_object_must_be_graspable():
    """A held object the gripper cannot hold names 'held' and lists the graspable types."""
    error = error_of(scene(held="tray"))
    assert isinstance(error, SceneFileError)
    message = str(error)
    assert "'held'" in message and "'tray'" in message and "cannot hold" in message
    assert all(name in message for name, t in CATALOG.items() if t.graspable)


def test_held_object_problems():
    """A held object that is unknown, not a name, or also on the table is rejected naming 'held'."""
    unknown = error_of(scene(held="spoon"))
    assert isinstance(unknown, UnknownObjectError) and "field 'held'" in str(unknown)
    assert "'held'" in str(error_of(scene(held=3)))
    assert "also on the table" in str(error_of(scene(held="duck")))


def test_unknown_top_level_field():
    """An unknown top-level field is named and the allowed fields are listed."""
    message = str(error_of(scene(camera="oblique")))
    assert "unknown field(s) camera" in message and "allowed: format, objects" in message


def test_unknown_object_field():
    """An unknown field inside an object is named with the object's index and the allowed fields."""
    message = str(error_of(with_object(rotation=1.0)))
    assert "objects[0]" in message and "unknown field(s) rotation" in message and "allowed: name, position" in message


def test_wrong_format_version():
    """Another format version is named together with the version this code reads."""
    message = str(error_of(scene(format="assistant-scene/9")))
    assert "'format'" in message and "assistant-scene/9" in message and SCENE_FORMAT in message


@pytest.mark.parametrize("color, words", [
    ([1.0, 0.5], "color must be"),
    ([1.0, 0.5, 2.0], "0..1"),
    (["red", 0, 0], "color must be a number"),
])
def test_bad_color(color, words):
    """A colour that is not 3 or 4 numbers in 0..1 names objects[i].color."""
    message = str(error_of(with_object(color=color)))
    assert "objects[0].color" in message and words in message


def test_z_below_the_table():
    """An explicit bottom height below the table top names objects[i].z and the table height."""
    message = str(error_of(with_object(z=0.1)))
    assert "objects[0].z" in message and str(TABLE_HEIGHT) in message


def test_bad_yaw_and_name_types():
    """A non-numeric yaw names objects[i].yaw; a missing name names objects[i].name."""
    assert "objects[0].yaw must be a number" in str(error_of(with_object(yaw="north")))
    data = scene()
    del data["objects"][1]["name"]
    assert "objects[1].name" in str(error_of(data))


def test_malformed_lighting():
    """A lighting object missing its fields names 'lighting' and what it needs."""
    message = str(error_of(scene(lighting={"direction": [0, 0, 1]})))
    assert "'lighting'" in message and "ambient" in message


@pytest.mark.slow
def test_built_scene_forms_the_relations_it_was_written_for():
    """A hand-written scene (duck on the book, ball in the bowl) settles so that the oracle confirms both."""
    spec = parse_scene({
        "objects": [
            {"name": "book", "position": [0.50, 0.10], "yaw": 0.2},
            {"name": "duck", "position": [0.50, 0.10]},
            {"name": "bowl", "position": [0.45, -0.15]},
            {"name": "ball", "position": [0.45, -0.15]},
        ],
        "viewpoint": "oblique",
    })
    viewer = ViewerFrame.from_camera_pose(spec.viewpoint.world_T_camera())
    with spec.build(camera=CameraSettings(width=160, height=120)) as world:
        geometry = world.geometries()
        duck_on_book = judge(geometry["duck"], geometry["book"], viewer)
        ball_in_bowl = judge(geometry["ball"], geometry["bowl"], viewer)
        assert duck_on_book.holding == (Relation.ON_TOP,)
        assert ball_in_bowl.holding == (Relation.INSIDE,)
        # the bowl stands to the right of the book as seen from the robot's side (-y is right)
        assert judge(geometry["bowl"], geometry["book"], viewer).holding == (Relation.RIGHT,)


def test_non_finite_numbers_are_refused():
    """NaN and infinity (which Python's json module accepts) are refused by field."""
    data = {"objects": [{"name": "book", "position": [0.5, 0.1], "yaw": float("nan")}]}
    with pytest.raises(SceneFileError, match=r"objects\[0\]\.yaw must be a finite number"):
        parse_scene(data)


def test_scale_round_trips_and_is_bounded():
    """`scale` survives save and load; factors outside 0.1..10, sizes beyond 0.5..45 cm or the wrong
    length name the field."""
    spec = parse_scene(with_object(scale=[1.2, 0.8, 1.0]))
    assert spec.objects[0].scale == (1.2, 0.8, 1.0) and spec.objects[1].scale is None
    assert parse_scene(json.loads(json.dumps(spec.to_json()))) == spec
    assert "objects[0].scale" in str(error_of(with_object(scale=[1.0, 1.0])))
    message = str(error_of(with_object(scale=[12.0, 1.0, 1.0])))
    assert "objects[0].scale" in message and "0.1..10" in message
    name = with_object(scale=[1.0, 1.0, 1.0])["objects"][0]["name"]
    too_long = 0.5 / CATALOG[name].size[0]
    message = str(error_of(with_object(scale=[too_long, 1.0, 1.0])))
    assert "objects[0].scale" in message and "0.5..45 cm" in message and name in message


def test_a_scaled_object_is_built_at_its_instance_size():
    """The world builds a scaled book at the scaled size, and its geometry (what the oracle judges) follows."""
    spec = parse_scene({"objects": [{"name": "book", "position": [0.5, 0.0], "scale": [1.5, 0.5, 2.0]},
                                    {"name": "bowl", "position": [0.4, -0.2], "scale": [1.2, 1.2, 0.8]}]})
    with spec.build(camera=CameraSettings(width=64, height=48), settle=False) as world:
        book = CATALOG["book"].size
        assert world.objects["book"].extents == pytest.approx((1.5 * book[0], 0.5 * book[1], 2.0 * book[2]))
        assert world.objects["book"].otype.size == pytest.approx(world.objects["book"].extents)
        bowl = world.objects["bowl"].otype
        assert bowl.wall == CATALOG["bowl"].wall  # walls keep their thickness
        assert bowl.interior_size[2] == pytest.approx(0.8 * CATALOG["bowl"].size[2] - CATALOG["bowl"].wall)


@pytest.mark.parametrize("position, name", [([-0.06, 0.0], "book"), ([0.5, 0.70], "book"), ([0.5, -0.72], "bowl"),
                                            ([0.97, 0.0], "cube")])
def test_an_object_hanging_over_the_table_edge_is_refused(position, name):
    """An object whose centre is on the table but whose footprint hangs over its edge names the object and the range."""
    error = error_of(with_object(name=name, position=position, yaw=0.0))
    assert isinstance(error, SceneFileError)
    message = str(error)
    assert "objects[0].position" in message and f"the {name} hang over the table edge" in message
    assert "keep its centre within x" in message


def test_an_object_in_the_robots_place_is_refused_where_a_robot_works():
    """The box at x 0.95 stands where the arm stands: a scene a robot works in is refused, naming it and the fix.

    A camera-only use of the same file (a dataset scene) may keep it: no arm knocks it over there.
    """
    spec = parse_scene({"objects": [{"name": "box", "position": [0.80, 0.0]}, {"name": "bowl", "position": [0.45, -0.15]}],
                        "held": "mug"})
    with pytest.raises(SceneFileError) as info:
        check_robot_clearance(spec, "s.json")
    message = str(info.value)
    assert message.startswith("s.json: objects[0].position [0.8, 0]") and "the box into the robot's place" in message
    assert "move it to x <= 0.77" in message
    check_robot_clearance(parse_scene({"objects": [{"name": "box", "position": [0.75, 0.0]}]}))


def test_the_robots_place_depends_on_the_objects_height():
    """A flat book may stand closer to the robot than a tall bottle, whose top would meet the UR5's folded elbow."""
    check_robot_clearance(parse_scene({"objects": [{"name": "book", "position": [0.74, 0.0]}]}))
    with pytest.raises(SceneFileError, match="the bottle into the robot's place"):
        check_robot_clearance(parse_scene({"objects": [{"name": "bottle", "position": [0.77, 0.0]}]}))
    with pytest.raises(SceneFileError, match="the book into the robot's place"):  # stacked high, its top is tall
        check_robot_clearance(parse_scene({"objects": [{"name": "book", "position": [0.74, 0.0], "z": 0.90}]}))


VIEW = {"target": [0.5, 0.0, 0.625], "distance": 1.0, "azimuth": 0.0, "elevation": 45.0}
LIGHT = Lighting().to_json()


@pytest.mark.parametrize("overrides, words", [
    ({"viewpoint": {**VIEW, "fov": 0}}, "'viewpoint'.fov is 0; give a number in 10..120 degrees"),
    ({"viewpoint": {**VIEW, "distance": -1.0}}, "'viewpoint'.distance is -1.0; give a number in 0.2..5"),
    ({"viewpoint": {**VIEW, "distance": float("nan")}}, "'viewpoint'.distance must be a finite number"),
    ({"viewpoint": {**VIEW, "elevation": 100}}, "'viewpoint'.elevation is 100"),
    ({"viewpoint": {**VIEW, "target": [0.5, 0.0]}}, "'viewpoint'.target must be a list of three numbers"),
    ({"lighting": {**LIGHT, "direction": [0, 0, 0]}}, "'lighting'.direction is [0, 0, 0]"),
    ({"lighting": {**LIGHT, "ambient": -5}}, "'lighting'.ambient is -5; give a number in 0..2"),
    ({"lighting": {**LIGHT, "diffuse": float("inf")}}, "'lighting'.diffuse must be a finite number"),
    ({"lighting": {**LIGHT, "shadow": "yes"}}, "'lighting'.shadow must be true or false"),
    ({"tablecloth": []}, "field 'tablecloth' is []"),
])
def test_every_numeric_field_is_checked_for_range_and_finiteness(overrides, words):
    """A camera at fov 0 or a negative distance, an unlit or infinite light: refused naming the field and the range,
    instead of a division by zero or a blank image later blamed on visibility."""
    error = error_of(scene(**overrides))
    assert isinstance(error, SceneFileError) and words in str(error)


@pytest.mark.parametrize("fields, words", [({"yaw": 1e308}, "objects[0].yaw is 1e+308"),
                                           ({"z": 1e9}, "more than 1 m above the table top")])
def test_object_yaw_and_height_have_ranges(fields, words):
    """A yaw or bottom height far outside any table scene names the field."""
    assert words in str(error_of(with_object(**fields)))


def test_json_nested_too_deeply_is_a_scene_file_error(tmp_path):
    """100 000 nested brackets: a one-line message naming the file, not a RecursionError."""
    path = tmp_path / "deep.json"
    path.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(SceneFileError, match="nested too deeply"):
        load_scene(path)
