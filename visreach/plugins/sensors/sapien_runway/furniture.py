"""The default airport furniture of the `sapien-runway` scene: what a real runway holds besides its
centreline and edge lines, as the declarative `runway.markings` list (each element one
`MarkingConfig`, with a `note` saying what it is).

The layout follows the FAA's precision-runway pattern (AC 150/5340-1), scaled to a 20 m wide runway
whose +py end points north (so it is runway 36), with its landing threshold at py = -40 m:

    py -34 .. -4    threshold marking: 2 x 3 longitudinal stripes ("piano keys") either side of the centre
    py   8 .. 26    designation "36", seven-segment digits 18 m tall, upright for an aircraft rolling to +py
    py 110 .. 132.5 touchdown-zone bars (150 m past the threshold): 2 bars each side, 3.6 and 6.9 m
                    from the centreline -- the side-stripe marking of the paper's finding 2 (a white bar
                    beside the centreline that a network can take for a centreline dash)
    py 260 .. 305   aiming-point bars (300 m past the threshold), 5 m either side of the centre
    py 410 .. 432.5 touchdown-zone bars, second group (2 bars each side)
    py 130 .. 235   right exit taxiway: yellow lead-in line leaving the centreline, and the taxiway's
                    pavement and centreline across the grass
    py 160 .. 260   left entrance taxiway: pavement and centreline from the grass, lead-in joining the
                    centreline
    py  95 .. 236   pavement variation: four repair patches (lighter and darker asphalt) and five
                    rubber streaks along the main-gear tracks of the touchdown zone

The verification box (py 100-250) and the view ahead of it (up to ~150 m) hold the touchdown zone,
both taxiways, the patches and skid marks, and the aiming point; the threshold and designation are
seen by aircraft rolling from the start of the runway. The edge lights (the `edge_light_*` options of
the runway) stand every 30 m just outside both edge lines and are lit when it is dark.
"""

from __future__ import annotations

THRESHOLD_PY = -40.0
RUBBER = (0.045, 0.043, 0.04)

# seven-segment digits on a unit cell: x across (0 left .. 1 right), y downtrack (0 near .. 1 far)
_SEGMENTS = {
    "a": ((0, 1), (1, 1)), "b": ((1, 0.5), (1, 1)), "c": ((1, 0), (1, 0.5)), "d": ((0, 0), (1, 0)),
    "e": ((0, 0), (0, 0.5)), "f": ((0, 0.5), (0, 1)), "g": ((0, 0.5), (1, 0.5)),
}
_DIGITS = {
    "0": "abcdef", "1": "bc", "2": "abdeg", "3": "abcdg", "4": "bcfg", "5": "acdfg", "6": "acdefg",
    "7": "abc", "8": "abcdefg", "9": "abcdfg",
}


def designation(text: str, py0: float, height: float = 18.0, digit_width: float = 5.0, gap: float = 2.0,
                stroke: float = 1.2) -> list[dict]:
    """The runway number as seven-segment strips, centred on the centreline, `height` m long from py0."""
    total = len(text) * digit_width + (len(text) - 1) * gap
    out = []
    for i, ch in enumerate(text):
        x0 = -total / 2 + i * (digit_width + gap)
        for seg in _DIGITS[ch]:
            (ax, ay), (bx, by) = _SEGMENTS[seg]
            out.append(dict(
                kind="designation", note=f"runway designation '{text}', digit {ch}, segment {seg}",
                px_start=x0 + ax * digit_width, py_start=py0 + ay * height,
                px_end=x0 + bx * digit_width, py_end=py0 + by * height, width=stroke,
            ))
    return out


def _pair(kind: str, note: str, py0: float, length: float, inner: float, width: float, count: int,
          spacing: float) -> list[dict]:
    """The same bars mirrored on both sides of the centreline, the first centred `inner` m off it."""
    return [
        dict(kind=kind, note=f"{note} ({side})", py_start=py0, py_end=py0 + length, px_start=sign * inner,
             px_end=sign * inner, width=width, count=count, spacing=sign * spacing)
        for sign, side in ((-1.0, "left"), (1.0, "right"))
    ]


AIRPORT_MARKINGS: list[dict] = [
    *_pair("threshold", "threshold marking, 30 m stripes 6 m past the threshold", THRESHOLD_PY + 6, 30.0,
           inner=1.8, width=1.8, count=3, spacing=2.9),
    *designation("36", THRESHOLD_PY + 48.0),
    *_pair("side-stripe", "touchdown-zone bars 150 m past the threshold (finding 2's side-strip marking)",
           THRESHOLD_PY + 150.0, 22.5, inner=3.6, width=1.8, count=2, spacing=3.3),
    *_pair("side-stripe", "aiming-point bar 300 m past the threshold", THRESHOLD_PY + 300.0, 45.0,
           inner=5.0, width=3.0, count=1, spacing=0.0),
    *_pair("side-stripe", "touchdown-zone bars 450 m past the threshold", THRESHOLD_PY + 450.0, 22.5,
           inner=3.6, width=1.8, count=2, spacing=3.3),
    # right exit taxiway: the lead-in peels off the centreline and runs onto the taxiway
    dict(kind="lead-in", note="right exit lead-in line, leaving the centreline", py_start=130.0, py_end=170.0,
         px_start=1.0, px_end=5.0, width=0.3),
    dict(kind="lead-in", note="right exit lead-in line, reaching the runway edge", py_start=170.0, py_end=195.0,
         px_start=5.0, px_end=10.5, width=0.3),
    dict(kind="pavement", note="right exit taxiway pavement over the grass", py_start=190.0, py_end=235.0,
         px_start=9.0, px_end=40.0, width=15.0),
    dict(kind="lead-in", note="right exit taxiway centreline", py_start=195.0, py_end=235.0, px_start=10.5,
         px_end=40.0, width=0.3),
    # left entrance taxiway: joins from the grass, its lead-in merging into the centreline
    dict(kind="pavement", note="left entrance taxiway pavement over the grass", py_start=160.0, py_end=205.0,
         px_start=-40.0, px_end=-9.0, width=15.0),
    dict(kind="lead-in", note="left entrance taxiway centreline", py_start=160.0, py_end=200.0, px_start=-40.0,
         px_end=-10.5, width=0.3),
    dict(kind="lead-in", note="left entrance lead-in line, from the runway edge", py_start=200.0, py_end=225.0,
         px_start=-10.5, px_end=-5.0, width=0.3),
    dict(kind="lead-in", note="left entrance lead-in line, joining the centreline", py_start=225.0, py_end=260.0,
         px_start=-5.0, px_end=-1.0, width=0.3),
    # pavement variation
    dict(kind="pavement", note="concrete repair patch (lighter)", py_start=150.0, py_end=158.0, px_start=-1.0,
         px_end=-1.0, width=6.0, color=(0.2, 0.198, 0.19)),
    dict(kind="pavement", note="fresh asphalt patch (darker)", py_start=200.0, py_end=212.0, px_start=6.0,
         px_end=6.0, width=4.0, color=(0.09, 0.089, 0.087)),
    dict(kind="pavement", note="old repair patch (lighter)", py_start=95.0, py_end=103.0, px_start=-6.0,
         px_end=-6.0, width=3.0, color=(0.19, 0.188, 0.18)),
    dict(kind="pavement", note="sealed patch (darker)", py_start=228.0, py_end=236.0, px_start=2.0, px_end=2.0,
         width=5.0, color=(0.1, 0.099, 0.096)),
    dict(kind="skid-mark", note="rubber streak, right main gear", py_start=112.0, py_end=175.0, px_start=2.3,
         px_end=2.1, width=0.5),
    dict(kind="skid-mark", note="rubber streak, left main gear", py_start=115.0, py_end=168.0, px_start=-2.4,
         px_end=-2.2, width=0.5),
    dict(kind="skid-mark", note="rubber streak, right main gear", py_start=180.0, py_end=240.0, px_start=2.8,
         px_end=2.6, width=0.4),
    dict(kind="skid-mark", note="rubber streak, left main gear", py_start=190.0, py_end=250.0, px_start=-2.7,
         px_end=-3.0, width=0.4),
    dict(kind="skid-mark", note="faint rubber streak near the centre", py_start=135.0, py_end=205.0,
         px_start=0.9, px_end=1.1, width=0.35, color=(0.08, 0.078, 0.075)),
]
