"""Procedural FAH tools: each an assembly of named primitive parts, varied per sample.

Every builder takes a numpy ``Generator`` and returns a :class:`Tool` whose proportions,
colours and textures are drawn from it, with a functional region for each of its FAH tasks
(the part, the area and the functional finger). Tool frame: z up, resting on z = 0.
"""

from __future__ import annotations

import colorsys
from collections.abc import Callable

import numpy as np

from gaafdex_core.data.synth.shapes import (
    FunctionalRegion,
    Part,
    Tool,
    rotation_rpy,
    rotation_z_to,
)
from gaafdex_core.geometry import pose
from gaafdex_core.meshes import TEXTURES
from gaafdex_core.taxonomy import PAIR_GESTURE

X, Y, Z = np.eye(3)
#: Scanned tools' YAML files (``gaafdex synth dataset --scans``); None or () for none.
Scans = tuple[str, ...] | None


class _Builder:
    """Collects parts with random colours and textures for one tool sample."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.parts: list[Part] = []

    def colour(self, hue: float | None = None, *, sat: tuple[float, float] = (0.4, 0.9),
               val: tuple[float, float] = (0.35, 0.95)) -> tuple[float, float, float]:
        h = self.rng.uniform() if hue is None else (hue + self.rng.normal(0, 0.03)) % 1.0
        r, g, b = colorsys.hsv_to_rgb(h, self.rng.uniform(*sat), self.rng.uniform(*val))
        return (float(r), float(g), float(b))

    def grey(self, lo: float = 0.15, hi: float = 0.85) -> tuple[float, float, float]:
        v = float(self.rng.uniform(lo, hi))
        return (v, v, v * float(self.rng.uniform(0.95, 1.05)))

    def u(self, lo: float, hi: float) -> float:
        return float(self.rng.uniform(lo, hi))

    def add(self, name: str, kind: str, size: tuple[float, ...], T: np.ndarray,
            rgb: tuple[float, float, float], *, textured: bool = True) -> Part:
        texture = str(self.rng.choice(TEXTURES)) if textured else "plain"
        part = Part(name, kind, tuple(float(s) for s in size), T, rgb, texture,
                    texture_scale=self.u(0.006, 0.03), texture_strength=self.u(0.1, 0.35))
        self.parts.append(part)
        return part

    def box(self, name: str, size: tuple[float, float, float], centre, R=None, rgb=None,
            **kw) -> Part:
        return self.add(name, "box", size, pose(R, centre), rgb or self.colour(), **kw)

    def cyl(self, name: str, radius: float, length: float, centre, axis=Z, rgb=None,
            **kw) -> Part:
        return self.add(name, "cylinder", (radius, length), pose(rotation_z_to(axis), centre),
                        rgb or self.colour(), **kw)

    def sphere(self, name: str, radius: float, centre, rgb=None, **kw) -> Part:
        return self.add(name, "sphere", (radius,), pose(None, centre), rgb or self.colour(),
                        **kw)

    def torus(self, name: str, major: float, minor: float, centre, axis=Z, rgb=None,
              **kw) -> Part:
        return self.add(name, "torus", (major, minor), pose(rotation_z_to(axis), centre),
                        rgb or self.colour(), **kw)


def region(part: Part, local_point, local_normal, radius: float, finger: str
           ) -> FunctionalRegion:
    """A functional region on ``part`` around a point given in the part's frame."""
    return FunctionalRegion(part.name, part.surface_point(local_point),
                            part.direction(local_normal), radius, finger)


# ---------------------------------------------------------------------------- builders


def drill(rng: np.random.Generator) -> Tool:
    b = _Builder(rng)
    main = b.colour()
    bw, bd, bh = b.u(0.06, 0.08), b.u(0.07, 0.09), b.u(0.025, 0.035)
    b.box("battery", (bw, bd, bh), (0, 0, bh / 2), rgb=b.grey(0.1, 0.3))
    hw, hd, hh = b.u(0.03, 0.038), b.u(0.026, 0.032), b.u(0.09, 0.12)
    tilt = b.u(0.1, 0.3)
    Rh = rotation_rpy(0, -tilt, 0)
    hc = np.array([0, 0, bh]) + Rh @ np.array([0, 0, hh / 2])
    handle = b.box("handle", (hw, hd, hh), hc, Rh, rgb=main)
    top = np.array([0, 0, bh]) + Rh @ np.array([0, 0, hh])
    r, length = b.u(0.026, 0.034), b.u(0.15, 0.19)
    body_c = top + np.array([0.015, 0, r * 0.9])
    b.cyl("body", r, length, body_c, axis=X, rgb=main)
    b.cyl("chuck", r * 0.55, b.u(0.03, 0.05), body_c + np.array([length / 2 + 0.02, 0, 0]), axis=X,
          rgb=b.grey(0.1, 0.4))
    tsize = (b.u(0.01, 0.014), b.u(0.012, 0.016), b.u(0.022, 0.03))
    trig_c = hc + Rh @ np.array([hw / 2 + tsize[0] / 2 - 0.002, 0, hh / 2 - tsize[2] / 2 - 0.012])
    trigger = b.box("trigger", tsize, trig_c, Rh, rgb=b.colour(b.u(0, 1)), textured=False)
    return Tool("drill", b.parts, {
        "press": region(trigger, (tsize[0] / 2, 0, 0), (1, 0, 0), 0.014, "index"),
        "hold": region(handle, (hw / 2, 0, 0), (1, 0, 0), 0.028, "index"),
    })


def spraybottle(rng: np.random.Generator) -> Tool:
    b = _Builder(rng)
    r, h = b.u(0.03, 0.042), b.u(0.13, 0.18)
    b.cyl("body", r, h, (0, 0, h / 2), rgb=b.colour(sat=(0.2, 0.8), val=(0.5, 1.0)))
    nr, nh = b.u(0.012, 0.016), b.u(0.02, 0.035)
    b.cyl("neck", nr, nh, (0, 0, h + nh / 2), rgb=b.grey(0.7, 0.95))
    head_col = b.colour()
    hs = (b.u(0.06, 0.08), b.u(0.026, 0.034), b.u(0.03, 0.04))
    head_c = np.array([0.012, 0, h + nh + hs[2] / 2])
    b.box("head", hs, head_c, rgb=head_col)
    b.cyl("nozzle", 0.006, 0.012, head_c + np.array([hs[0] / 2 + 0.006, 0, 0.004]), axis=X,
          rgb=b.grey(0.1, 0.3))
    ts = (b.u(0.009, 0.012), b.u(0.016, 0.02), b.u(0.04, 0.05))
    Rt = rotation_rpy(0, b.u(0.15, 0.3), 0)
    trig_c = head_c + np.array([hs[0] / 2 - 0.012, 0, -hs[2] / 2 - ts[2] / 2 + 0.004])
    trigger = b.box("trigger", ts, trig_c, Rt, rgb=head_col, textured=False)
    return Tool("spraybottle", b.parts, {
        "press": region(trigger, (ts[0] / 2, 0, 0), (1, 0, 0), 0.014, "index"),
    })


def kettle(rng: np.random.Generator) -> Tool:
    b = _Builder(rng)
    main = b.colour(sat=(0.0, 0.6))
    r, h = b.u(0.065, 0.085), b.u(0.14, 0.18)
    b.cyl("body", r, h, (0, 0, h / 2), rgb=main)
    b.cyl("lid", r * 0.7, 0.012, (0, 0, h + 0.006), rgb=b.grey(0.2, 0.8))
    b.sphere("knob", 0.012, (0, 0, h + 0.02), rgb=b.grey(0.05, 0.3))
    spout_dir = np.array([1.0, 0, b.u(0.6, 1.0)])
    b.cyl("spout", 0.011, 0.07, np.array([r + 0.015, 0, h * 0.6]), axis=spout_dir, rgb=main)
    hcol = b.grey(0.05, 0.35)
    gap = b.u(0.03, 0.04)
    z0, z1 = h * 0.2, h * 0.85
    bar = b.box("handle", (0.016, 0.022, z1 - z0), (-(r + gap), 0, (z0 + z1) / 2), rgb=hcol)
    b.box("handle_top", (gap + 0.008, 0.022, 0.016), (-(r + gap / 2), 0, z1), rgb=hcol)
    b.box("handle_bottom", (gap + 0.008, 0.022, 0.016), (-(r + gap / 2), 0, z0), rgb=hcol)
    switch = b.box("switch", (0.012, 0.014, 0.008), (-(r + gap * 0.55), 0, z1 + 0.012),
                   rgb=b.colour(b.u(0, 1), sat=(0.7, 1.0), val=(0.7, 1.0)), textured=False)
    return Tool("kettle", b.parts, {
        "click": region(switch, (0, 0, 0.004), (0, 0, 1), 0.009, "index"),
        "hold": region(bar, (-0.008, 0, 0), (-1, 0, 0), 0.03, "index"),
    })


def flashlight(rng: np.random.Generator) -> Tool:
    b = _Builder(rng)
    main = b.colour()
    hr = b.u(0.022, 0.03)
    r, length = hr * b.u(0.6, 0.8), b.u(0.11, 0.16)
    body = b.cyl("body", r, length, (0, 0, hr), axis=X, rgb=main)
    b.cyl("head", hr, b.u(0.035, 0.05), (length / 2 + 0.02, 0, hr), axis=X, rgb=main)
    b.cyl("lens", hr * 0.85, 0.003, (length / 2 + 0.046, 0, hr), axis=X,
          rgb=(0.95, 0.95, 0.8), textured=False)
    bs = (b.u(0.012, 0.018), b.u(0.008, 0.012), 0.006)
    button = b.box("button", bs, (length * 0.2, 0, hr + r + bs[2] / 2 - 0.001),
                   rgb=b.colour(b.u(0, 1), sat=(0.8, 1.0)), textured=False)
    # cylinder local frame: z along the tool's x; the body's top is local −x
    return Tool("flashlight", b.parts, {
        "click": region(button, (0, 0, bs[2] / 2), (0, 0, 1), 0.01, "thumb"),
        "hold": region(body, (-r, 0, -0.02), (-1, 0, 0), 0.03, "index"),
    })


def bottle(rng: np.random.Generator) -> Tool:
    b = _Builder(rng)
    r, h = b.u(0.028, 0.04), b.u(0.13, 0.2)
    body = b.cyl("body", r, h, (0, 0, h / 2), rgb=b.colour(sat=(0.1, 0.7), val=(0.4, 1.0)))
    b.cyl("shoulder", r * 0.6, 0.025, (0, 0, h + 0.0125), rgb=body.rgb)
    nh = b.u(0.015, 0.025)
    b.cyl("neck", 0.013, nh, (0, 0, h + 0.025 + nh / 2), rgb=body.rgb)
    cr, ch = b.u(0.015, 0.018), b.u(0.016, 0.024)
    cap = b.cyl("cap", cr, ch, (0, 0, h + 0.025 + nh + ch / 2), rgb=b.colour(), textured=False)
    return Tool("bottle", b.parts, {
        "open": region(cap, (cr, 0, 0), (1, 0, 0), 0.014, "thumb"),
        "hold": region(body, (r, 0, 0.0), (1, 0, 0), 0.035, "index"),
    })


def cup(rng: np.random.Generator) -> Tool:
    b = _Builder(rng)
    main = b.colour(sat=(0.1, 0.9), val=(0.4, 1.0))
    r, h = b.u(0.035, 0.048), b.u(0.08, 0.11)
    body = b.cyl("body", r, h, (0, 0, h / 2), rgb=main)
    b.cyl("rim", r * 0.88, 0.002, (0, 0, h + 0.0008), rgb=(0.15, 0.1, 0.05), textured=False)
    gap = b.u(0.018, 0.026)
    z0, z1 = h * 0.25, h * 0.8
    b.box("handle", (0.01, 0.012, z1 - z0), (r + gap, 0, (z0 + z1) / 2), rgb=main)
    b.box("handle_top", (gap + 0.004, 0.012, 0.01), (r + gap / 2, 0, z1), rgb=main)
    b.box("handle_bottom", (gap + 0.004, 0.012, 0.01), (r + gap / 2, 0, z0), rgb=main)
    return Tool("cup", b.parts, {
        "hold": region(body, (0, -r, 0), (0, -1, 0), 0.03, "index"),
    })


def knife(rng: np.random.Generator) -> Tool:
    b = _Builder(rng)
    hl, hw, hh = b.u(0.09, 0.12), b.u(0.018, 0.024), b.u(0.014, 0.02)
    handle = b.box("handle", (hl, hw, hh), (-hl / 2, 0, hh / 2), rgb=b.colour(val=(0.2, 0.7)))
    bl, bw = b.u(0.11, 0.17), b.u(0.022, 0.035)
    blade = b.box("blade", (bl, bw, 0.0025), (bl / 2, 0, hh / 2),
                  rgb=b.grey(0.7, 0.92), textured=False)
    return Tool("knife", b.parts, {
        "hold": region(handle, (0, 0, hh / 2), (0, 0, 1), 0.035, "index"),
        "clamp": region(blade, (-bl / 2 + 0.03, 0, 0.00125), (0, 0, 1), 0.02, "index"),
    })


def scissors(rng: np.random.Generator) -> Tool:
    b = _Builder(rng)
    metal = b.grey(0.6, 0.9)
    bl, ang = b.u(0.08, 0.11), b.u(0.12, 0.25)
    for i, sign in enumerate((1, -1)):
        R = rotation_rpy(0, 0, sign * ang / 2)
        b.box(f"blade_{i}", (bl, 0.012, 0.003), R @ np.array([bl / 2, 0, 0]) + [0, 0, 0.006 +
                                                                              0.003 * i],
              R, rgb=metal, textured=False)
    b.cyl("pivot", 0.005, 0.01, (0, 0, 0.007), rgb=b.grey(0.1, 0.3), textured=False)
    col = b.colour()
    R0, r0 = b.u(0.016, 0.022), 0.0045
    loops = []
    for i, sign in enumerate((1, -1)):
        c = np.array([-0.03 - R0, sign * (R0 * 0.9), 0.006])
        loops.append(b.torus(f"loop_{i}", R0, r0, c, rgb=col))
        b.box(f"shank_{i}", (0.03, 0.007, 0.005), (-0.015, sign * 0.006, 0.006),
              rotation_rpy(0, 0, -sign * 0.35), rgb=col)
    return Tool("scissors", b.parts, {
        "grip": region(loops[0], (R0, 0, r0), (0, 0, 1), 0.012, "thumb"),
    })


def mouse(rng: np.random.Generator) -> Tool:
    b = _Builder(rng)
    ml, mw, mh = b.u(0.09, 0.115), b.u(0.055, 0.065), b.u(0.025, 0.034)
    col = b.colour(sat=(0.0, 0.5), val=(0.1, 0.9))
    b.box("body", (ml * 0.7, mw, mh), (-ml * 0.15, 0, mh / 2), rgb=col)
    b.cyl("front", mw / 2, ml * 0.3, (ml * 0.2, 0, mh / 2), axis=X, rgb=col)
    bcol = b.colour(sat=(0.0, 0.4))
    bt = 0.004
    left = b.box("left_button", (ml * 0.35, mw / 2 - 0.002, bt),
                 (ml * 0.17, -mw / 4, mh + bt / 2 - 0.0005), rgb=bcol, textured=False)
    b.box("right_button", (ml * 0.35, mw / 2 - 0.002, bt),
          (ml * 0.17, mw / 4, mh + bt / 2 - 0.0005), rgb=bcol, textured=False)
    return Tool("mouse", b.parts, {
        "click": region(left, (0, 0, bt / 2), (0, 0, 1), 0.015, "index"),
    })


def lightswitch(rng: np.random.Generator) -> Tool:
    b = _Builder(rng)
    pw, ph, pt = b.u(0.07, 0.09), b.u(0.09, 0.12), 0.01
    b.box("plate", (pt, pw, ph), (0, 0, ph / 2), rgb=b.grey(0.75, 0.97))
    b.box("stand", (0.05, pw, 0.006), (-0.02, 0, 0.003), rgb=b.grey(0.3, 0.6))
    rs = (0.008, pw * 0.35, ph * 0.4)
    rocker = b.box("rocker", rs, (pt / 2 + rs[0] / 2, 0, ph / 2), rotation_rpy(0, 0.06, 0),
                   rgb=b.colour(sat=(0.0, 0.3), val=(0.7, 1.0)), textured=False)
    return Tool("lightswitch", b.parts, {
        "click": region(rocker, (rs[0] / 2, 0, rs[2] * 0.25), (1, 0, 0), 0.012, "index"),
    })


def hammer(rng: np.random.Generator) -> Tool:
    b = _Builder(rng)
    r, length = b.u(0.011, 0.015), b.u(0.22, 0.3)
    hs = (b.u(0.025, 0.035), b.u(0.09, 0.12), b.u(0.025, 0.035))
    z = hs[2] / 2
    handle = b.cyl("handle", r, length, (-length / 2, 0, z), axis=X, rgb=b.colour(0.08))
    b.box("head", hs, (hs[0] / 2 - 0.005, 0, z), rgb=b.grey(0.2, 0.5), textured=False)
    return Tool("hammer", b.parts, {
        "hold": region(handle, (-r, 0, -(length / 2 - 0.05)), (-1, 0, 0), 0.035, "index"),
    })


def screwdriver(rng: np.random.Generator) -> Tool:
    b = _Builder(rng)
    r, length = b.u(0.013, 0.018), b.u(0.08, 0.11)
    handle = b.cyl("handle", r, length, (-length / 2, 0, r), axis=X, rgb=b.colour())
    sl = b.u(0.08, 0.13)
    b.cyl("shaft", 0.0035, sl, (sl / 2, 0, r), axis=X, rgb=b.grey(0.6, 0.85), textured=False)
    return Tool("screwdriver", b.parts, {
        "hold": region(handle, (-r, 0, 0.0), (-1, 0, 0), 0.03, "index"),
    })


BUILDERS: dict[str, Callable[[np.random.Generator], Tool]] = {
    f.__name__: f for f in (drill, spraybottle, kettle, flashlight, bottle, cup, knife,
                            scissors, mouse, lightswitch, hammer, screwdriver)
}

#: The FAH (task, tool) pairs our procedural tools cover.
SYNTH_PAIRS: tuple[tuple[str, str], ...] = tuple(
    pair for pair in PAIR_GESTURE if pair[1] in BUILDERS)


def make_tool(name: str, rng: np.random.Generator, scans: Scans = None) -> Tool:
    """A random sample of the named tool; with ``scans`` (YAML files of scanned tools,
    :mod:`gaafdex_core.data.synth.scanned`), the scan of this tool for its share of the
    samples (one more draw from ``rng``; none without a scan of it)."""
    for path in scans or ():
        from gaafdex_core.data.synth.scanned import load_scan

        spec = load_scan(path)
        if spec.tool == name:
            if rng.uniform() < spec.fraction:
                return spec.make()
            break
    tool = BUILDERS[name](rng)
    assert set(tool.regions) == {t for t, o in SYNTH_PAIRS if o == name}, (
        f"{name}: regions should cover exactly its FAH tasks")
    return tool
