import textwrap

import pytest

from edgedrive.config import ConfigError
from edgedrive.sim.conditions import get_condition, load_conditions
from edgedrive.sim.world import BUILTIN_WORLDS, load_world

GOOD = """
name: t
floor: {size: [2.0, 2.0]}
line:
  waypoints: [[0.5, 0.0], [0.0, 0.5], [-0.5, 0.0], [0.0, -0.5]]
"""


def _write(tmp_path, text: str):
    p = tmp_path / "w.yaml"
    p.write_text(textwrap.dedent(text))
    return p


def test_good_world_loads(tmp_path):
    w = load_world(_write(tmp_path, GOOD))
    assert w.line.closed and w.path.length == pytest.approx(3.2, rel=0.1)


@pytest.mark.parametrize("name", BUILTIN_WORLDS)
def test_builtin_worlds_load(name):
    w = load_world(name)
    assert w.name == name and w.path.length > 3.0


def test_figure8_has_tight_turns():
    w = load_world("figure8")
    radius = 1.0 / abs(w.path.curvature).max()
    assert 0.2 < radius < 0.4


@pytest.mark.parametrize(
    ("edit", "expect"),
    [
        (lambda s: s + "colour: [1, 2, 3]\n", ["w.yaml", "colour", "unknown key"]),
        (lambda s: s.replace("size: [2.0, 2.0]", "size: [2.0, wide]"), ["w.yaml", "floor.size[1]"]),
        (
            lambda s: s.replace("line:\n", "line:\n  width: 0.5\n"),
            ["line.width", "less than or equal to 0.1"],
        ),
        (
            lambda s: s.replace("[0.5, 0.0]", "[5.0, 0.0]"),
            ["line.waypoints[0]", "outside the floor"],
        ),
        (
            lambda s: s.replace(
                "floor: {size: [2.0, 2.0]}", "floor: {size: [2.0, 2.0], texture: marble}"
            ),
            ["floor.texture", "plain", "carpet"],
        ),
        (lambda s: s.replace("name: t\n", ""), ["name", "Field required"]),
        (
            lambda s: s + "distractors: [{type: puddle, center: [0, 0]}]\n",
            ["distractors[0]", "patch"],
        ),
        (lambda s: s + "line_color: 3\n", ["line_color", "unknown key"]),
    ],
)
def test_bad_world_errors_name_file_and_field(tmp_path, edit, expect):
    p = _write(tmp_path, edit(textwrap.dedent(GOOD)))
    with pytest.raises(ConfigError) as e:
        load_world(p)
    for word in expect:
        assert word in str(e.value), str(e.value)


def test_not_yaml_and_missing_file(tmp_path):
    p = tmp_path / "w.yaml"
    p.write_text("name: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_world(p)
    with pytest.raises(ConfigError, match="file not found"):
        load_world(tmp_path / "nope.yaml")
    with pytest.raises(ConfigError, match="oval"):
        load_world("no_such_world")


def test_conditions(tmp_path):
    conds = load_conditions()
    for name in ("nominal", "dim", "bright", "shadows", "warm"):
        assert name in conds
    with pytest.raises(ConfigError, match="nominal"):
        get_condition("foggy")
    p = tmp_path / "c.yaml"
    p.write_text("conditions:\n  foggy: {brightness: [1.2, 0.8]}\n")
    with pytest.raises(ConfigError, match="foggy.*brightness.*above high"):
        load_conditions(p)
    p.write_text("conditions:\n  foggy: {brightnes: 0.8}\n")
    with pytest.raises(ConfigError, match="brightnes: unknown key"):
        load_conditions(p)
    p.write_text("conditions:\n  foggy: {brightness: 0.8, contrast: [0.5, 0.7]}\n")
    assert load_conditions(p)["foggy"].brightness == (0.8, 0.8)


# -- image floors --------------------------------------------------------------------------

IMAGE_WORLD = """
name: photo
floor: {size: [2.0, 1.0], image: floor.png, image_resolution: 0.005}
line:
  waypoints: [[0.5, 0.0], [0.0, 0.3], [-0.5, 0.0], [0.0, -0.3]]
"""


def _halves(tmp_path, name="floor.png", shape=(200, 400)):
    """A floor image: red on the left (world x < 0), blue on the right."""
    import cv2
    import numpy as np

    img = np.zeros((*shape, 3), np.uint8)
    img[:, : shape[1] // 2] = (0, 0, 230)
    img[:, shape[1] // 2 :] = (230, 0, 0)
    cv2.imwrite(str(tmp_path / name), img)


def test_image_floor_loads_beside_the_yaml_and_renders(tmp_path, monkeypatch):
    from edgedrive.sim.topdown import floor_image

    _halves(tmp_path)
    p = _write(tmp_path, IMAGE_WORLD)
    monkeypatch.chdir(tmp_path.parent)  # relative to the world file, not the working folder
    w = load_world(p)
    assert w.floor.image == str(tmp_path / "floor.png")
    top = floor_image(w, px_per_m=100)
    left, right = top[50, 20], top[50, 180]  # BGR, under nominal light
    assert left[2] > 180 and left[0] < 40 and right[0] > 180 and right[2] < 40


def test_a_texture_condition_replaces_the_image_floor(tmp_path):
    import numpy as np

    from edgedrive.sim.conditions import sample
    from edgedrive.sim.render import Scene

    _halves(tmp_path)
    w = load_world(_write(tmp_path, IMAGE_WORLD))
    rng = np.random.default_rng(0)
    a = sample("textured", get_condition("textured"), rng)
    tex = Scene(w, a, rng, resolution=0.005).texture
    assert a.floor_texture is not None
    assert not (tex[:, :150, 2] > 180).all()  # the red half is gone


@pytest.mark.parametrize(
    ("edit", "shape", "expect"),
    [
        (
            lambda s: s.replace("floor.png", "nope.png"),
            None,
            ["floor: image:", "nope.png", "not found"],
        ),
        (lambda s: s, (150, 400), ["floor: image:", "floor.png is 400x150 px", "expected 400x200"]),
        (
            lambda s: s.replace(", image_resolution: 0.005", ""),
            None,
            ["floor.png", "image_resolution"],
        ),
        (
            lambda s: s.replace("image: floor.png", "image: floor.png, texture: wood"),
            None,
            ["floor.png", "not both"],
        ),
        (lambda s: s.replace("floor.png", "floor.gif"), None, ["floor.gif", "PNG or JPEG"]),
    ],
)
def test_bad_image_floor_is_one_error_naming_the_file(tmp_path, edit, shape, expect):
    _halves(tmp_path, shape=shape or (200, 400))
    (tmp_path / "floor.gif").write_bytes(b"GIF89a" + b"\0" * 20)
    p = _write(tmp_path, edit(IMAGE_WORLD))
    with pytest.raises(ConfigError) as err:
        load_world(p)
    msg = str(err.value)
    assert msg.count("\n") == 0 and "w.yaml" in msg, msg
    for word in expect:
        assert word in msg, msg


# -- procedural floors are baked as before image floors existed ----------------------------

#: SHA-256 (first 16 hex) of Scene.texture per (condition, world), seed [3, 1], 4 mm/px, as
#: baked by the renderer before image floors existed. Keyed by the libraries whose arithmetic
#: makes the bytes and whether the CPU has AVX-512 (OpenCV's kernels dispatch on it); another
#: platform skips, naming this table (record its digests with the code before a change).
PROCEDURAL_DIGESTS = {
    ("5.1.0", "2.4.6", True): {
        ("nominal", "oval"): "f7ada035433c3dd5",
        ("nominal", "figure8"): "2ca41184c41d56c0",
        ("nominal", "test_track"): "fb49ba3599d059e8",
        ("nominal", "signs_course"): "cd0b0208e24587d8",
        ("nominal", "signs_route"): "aade1b58654c91fc",
        ("textured", "oval"): "fc840e222626e3c1",
        ("textured", "figure8"): "ddbe9af9a943d074",
        ("textured", "test_track"): "c3707b4b3538e273",
        ("textured", "signs_course"): "62388db1d2057c5d",
        ("textured", "signs_route"): "22364dfd2fbc56ce",
        ("shadows", "oval"): "e43c47a9b1a780b7",
        ("shadows", "figure8"): "d0b4d53c9dbe0c2f",
        ("shadows", "test_track"): "aa9e4105714e428d",
        ("shadows", "signs_course"): "9529818128d30d14",
        ("shadows", "signs_route"): "665248b1155d021d",
    }
}


def _has_avx512() -> bool:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            return " avx512f" in fh.read()
    except OSError:
        return False


@pytest.mark.parametrize("condition", ["nominal", "textured", "shadows"])
@pytest.mark.parametrize("name", BUILTIN_WORLDS)
def test_procedural_floors_bake_byte_identically(name, condition, monkeypatch):
    import hashlib

    import cv2
    import numpy as np

    from edgedrive.sim import render
    from edgedrive.sim.conditions import sample

    def no_image(*_a, **_k):
        raise AssertionError("a procedural world took the image-floor path")

    monkeypatch.setattr(render, "image_floor", no_image)
    digests = PROCEDURAL_DIGESTS.get((cv2.__version__, np.__version__, _has_avx512()))
    rng = np.random.default_rng([3, 1])
    a = sample(condition, get_condition(condition), rng)
    tex = render.Scene(load_world(name), a, rng, resolution=0.004).texture
    if digests is None:
        pytest.skip(
            f"PROCEDURAL_DIGESTS has none for OpenCV {cv2.__version__}, numpy {np.__version__}, "
            f"AVX-512 {_has_avx512()}"
        )
    assert hashlib.sha256(tex.tobytes()).hexdigest()[:16] == digests[(condition, name)]
