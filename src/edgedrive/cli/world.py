"""``edgedrive world``: make a world file of your own (``world from-photos``, ``world marker``).

``edgedrive worlds`` (plural) only lists what is built in: worlds, robots, conditions.
"""

from __future__ import annotations

import argparse
import sys

from edgedrive.cli.common import local_outputs, number, verb

DESCRIPTION = (
    "Make a world file of your own: `world from-photos` turns photos of your floor and tape "
    "(with a printed marker on it) into a world; `world marker` writes the marker to print. "
    "(`edgedrive worlds`, plural, lists the built-in worlds, robots and conditions.)"
)


def _cmd_from_photos(a: argparse.Namespace) -> int:
    from edgedrive.sim.floor_photos import parse_marker, parse_tape_color, world_from_photos
    from edgedrive.storage.paths import input_path, output_folder

    marker = parse_marker(a.marker)
    color = parse_tape_color(a.tape_color)
    photos = [str(input_path(p)) for p in a.photos]
    with output_folder(a.out) as out:
        rec = world_from_photos(
            photos,
            marker,
            out,
            name=a.name,
            tape_color=color,
            tape_width_m=a.tape_width,
            line=a.line,
            reverse=a.reverse,
            resolution=a.resolution,
            spacing=a.spacing,
            max_m_per_px=a.max_m_per_px,
            margin=a.margin,
        )
    s = rec.summary()
    for p in rec.photos:
        if p.status != "used":
            print(f"skipped {p.name}: {p.status.replace('_', ' ')} ({p.reason})", file=sys.stderr)
    c = s["counts"]
    skipped = len(rec.photos) - c["used"]
    print(
        f"{len(rec.photos)} photos: {c['used']} used, {skipped} skipped "
        f"(no marker {c['no_marker']}, other marker {c['other_marker']}, "
        f"unreadable {c['unreadable']})"
    )
    ln = s["line"]
    r, g, b = ln["color_rgb"]
    print(
        f"floor {rec.floor_size_m[0]:.2f} x {rec.floor_size_m[1]:.2f} m; line "
        f"{'closed' if ln['closed'] else 'open'}, {ln['length_m']:.2f} m, {ln['waypoints']} "
        f"waypoints; tape {ln['tape']} #{r:02x}{g:02x}{b:02x}, {100 * ln['width_m']:.1f} cm wide "
        f"({rec.seconds:.1f} s)"
    )
    print(
        f"wrote {a.out}/world.yaml, floor.png, report.json; check {a.out}/check.png (the green "
        "line must lie on your tape), then: edgedrive sim --world "
        f"{a.out}/world.yaml"
    )
    return 0


def _cmd_marker(a: argparse.Namespace) -> int:
    from edgedrive.sim.floor_photos import write_marker_png
    from edgedrive.storage.paths import refuse_url

    refuse_url(a.out, "--out", "the marker is a file to print", "write it here, then "
               "`edgedrive storage push` it")  # fmt: skip
    px = write_marker_png(a.out, a.size, a.id, a.dict, a.dpi)
    print(
        f"wrote {a.out}: ArUco {a.dict} id {a.id}, {px} px at {a.dpi} dpi; print it at 100 % "
        f"and measure the black square: it must be {100 * a.size:g} cm, the SIZE to give "
        f"--marker aruco:{a.size:g}" + ("" if a.dict == "4x4_50" else f":dict={a.dict}")
    )
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    parser = verb(
        sub,
        "world",
        "make a world of your own floor (from photos) and the marker to photograph it by",
        "edgedrive world marker --out marker.png\n"
        "edgedrive world from-photos photos/ --marker aruco:0.15 --out worlds/kitchen\n"
        "edgedrive sim --world worlds/kitchen/world.yaml",
        description=DESCRIPTION,
    )
    verbs = parser.add_subparsers(dest="world_verb", metavar="VERB", required=True)

    s = verb(
        verbs,
        "from-photos",
        "photos of your floor with a marker on it -> a world file (floor image and tape line)",
        "edgedrive world from-photos photos/ --marker aruco:0.15 --out worlds/kitchen\n"
        "edgedrive world from-photos a.jpg b.jpg --marker checkerboard:9x6:0.025 "
        "--tape-color '#2040c0' --out worlds/desk",
        description=(
            "Photos of your track (a phone, or the robot's own camera), each showing the printed "
            "marker lying flat on the floor, become a world: the floor rectified top-down "
            "through the marker and stitched (floor.png), the tape traced into waypoints "
            "(world.yaml), and check.png to check it by. Photos without the marker are skipped "
            "and named; none usable is exit 1. See docs/worlds.md."
        ),
    )
    s.add_argument("photos", nargs="+", metavar="PHOTOS", help="photo files or folders of them")
    s.add_argument(
        "--marker",
        required=True,
        help="the marker on the floor: aruco:SIZE_M[:dict=4x4_50][:id=N] (SIZE_M the black "
        "square's side, m) or checkerboard:COLSxROWS:SQUARE_M (inner corners)",
    )
    s.add_argument(
        "--tape-color",
        default="auto",
        help="the tape: auto (picked), dark, light or #RRGGBB (default: auto)",
    )
    s.add_argument(
        "--tape-width",
        type=number(float, 0.005, 0.1),
        default=None,
        help="tape width in m (default: measured)",
    )
    s.add_argument(
        "--line",
        choices=("auto", "closed", "open"),
        default="auto",
        help="a loop or an open line (default: auto, as traced)",
    )
    s.add_argument(
        "--reverse",
        action="store_true",
        help="drive the other way (default: counter-clockwise seen from above for a loop)",
    )
    s.add_argument("--name", default=None, help="the world's name (default: the --out folder's)")
    s.add_argument(
        "--resolution",
        type=number(float, 0.0005, 0.02),
        default=0.002,
        help="floor image m per pixel (default: 0.002)",
    )
    s.add_argument(
        "--spacing",
        type=number(float, 0.01, 0.5),
        default=0.05,
        help="m between waypoints (default: 0.05)",
    )
    s.add_argument(
        "--max-m-per-px",
        type=number(float, 0.001, 0.05),
        default=0.008,
        help="use a photo only where one of its pixels covers at most this many m of floor "
        "(default: 0.008)",
    )
    s.add_argument(
        "--margin",
        type=number(float, 0.0, 5.0),
        default=0.5,
        help="floor kept around the line, m (default: 0.5)",
    )
    s.add_argument("--out", default="runs/world", help="output folder (default: runs/world)")
    s.set_defaults(func=_cmd_from_photos, outputs=local_outputs)

    m = verb(
        verbs,
        "marker",
        "write an ArUco marker PNG to print for `world from-photos`",
        "edgedrive world marker --out marker.png --size 0.15",
    )
    m.add_argument("--out", default="marker.png", help="PNG file (default: marker.png)")
    m.add_argument(
        "--size",
        type=number(float, 0.02, 0.5),
        default=0.15,
        help="the black square's side when printed, m (default: 0.15)",
    )
    m.add_argument("--id", type=number(int, 0, 49), default=0, help="marker id (default: 0)")
    m.add_argument("--dict", default="4x4_50", help="ArUco dictionary (default: 4x4_50)")
    m.add_argument("--dpi", type=number(int, 72, 1200), default=300, help="(default: 300)")
    m.set_defaults(func=_cmd_marker)
