"""Procedural street scenes from a seed: roads, sidewalks, facades, street furniture, vegetation, traffic.

World frame: x east (along the main street), y north, z up, metres; the road surface is z = 0 and
sidewalks are 0.15 m higher. ``make_world(seed)`` is reproducible: the same seed gives the same triangles.
Dynamic actors (moving cars, cyclists, pedestrians) carry a velocity; ``World.mesh_at(time_s)`` places
them at ``p0 + v * t`` so sequences see them move.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calib.sim.meshes import MeshBuilder, rot_z

CURB_H = 0.15
BLOCK_KINDS = ["buildings", "houses", "park", "open", "hedge"]
STYLES = {  # probabilities of BLOCK_KINDS per scene: city centre, suburb, green, mixed
    "urban": [0.7, 0.05, 0.1, 0.1, 0.05],
    "suburban": [0.1, 0.5, 0.1, 0.1, 0.2],
    "green": [0.05, 0.15, 0.3, 0.25, 0.25],
    "mixed": [0.3, 0.2, 0.15, 0.2, 0.15],
}
FACADE_COLOURS = [(0.8, 0.75, 0.62), (0.7, 0.7, 0.72), (0.85, 0.8, 0.7), (0.6, 0.55, 0.5), (0.9, 0.88, 0.82),
                  (0.75, 0.6, 0.45), (0.55, 0.6, 0.65)]
CAR_COLOURS = [((0.02, 0.02, 0.02), 0.03), ((0.85, 0.85, 0.85), 0.55), ((0.5, 0.5, 0.52), 0.35),
               ((0.6, 0.05, 0.05), 0.25), ((0.05, 0.1, 0.4), 0.12), ((0.15, 0.15, 0.16), 0.08),
               ((0.8, 0.75, 0.5), 0.45), ((0.1, 0.3, 0.15), 0.15)]  # (tint, reflectivity): black cars are dark


@dataclass
class Actor:
    """A moving object: a mesh in its own frame (x forward), placed at ``position + velocity * t`` with ``yaw``."""

    mesh: MeshBuilder
    position: np.ndarray
    yaw: float
    velocity: np.ndarray


@dataclass
class World:
    """A static street mesh, its moving actors, and where a vehicle can drive (lane centre lines)."""

    static: MeshBuilder
    actors: list[Actor]
    length_m: float
    road_half_width: float
    lanes_y: list[float]  # y of the lane centres on the main street (driving along +x for y < 0)
    intersections_x: list[float]
    seed: int
    kind: str = "street"
    meta: dict = field(default_factory=dict)
    parked_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # parked car centres (static)

    def clear_of_traffic(self, xy: np.ndarray, time_s: float = 0.0, radius: float = 3.0) -> bool:
        """True when ``xy`` is at least ``radius`` m from every car centre (parked, or moving at ``time_s``)."""
        centres = [self.parked_xy] + [(a.position + a.velocity * time_s)[None, :2] for a in self.actors]
        c = np.concatenate(centres)
        return bool(len(c) == 0 or np.min(np.linalg.norm(c - np.asarray(xy)[:2], axis=1)) >= radius)

    def drop_actors_near(self, path_xy: np.ndarray, times_s: np.ndarray, radius: float = 4.0) -> None:
        """Remove actors that come within ``radius`` m of the ego path (N, 2) at the matching times (N,)."""
        keep = []
        for a in self.actors:
            p = a.position[None, :2] + a.velocity[None, :2] * times_s[:, None]
            if np.min(np.linalg.norm(p - path_xy, axis=1)) >= radius:
                keep.append(a)
        self.actors = keep

    def mesh_at(self, time_s: float = 0.0) -> MeshBuilder:
        """The full scene at ``time_s``: static triangles plus every actor moved along its velocity."""
        out = MeshBuilder()
        out.extend(self.static)
        for a in self.actors:
            out.extend(a.mesh, rot_z(a.yaw), a.position + a.velocity * time_s)
        return out


# ---- objects, each built in a local frame: x forward, z up, origin on the ground ----

def car(rng: np.random.Generator) -> MeshBuilder:
    m = MeshBuilder()
    L, W = rng.uniform(3.8, 4.9), rng.uniform(1.7, 1.95)
    H = rng.uniform(1.35, 1.8) if rng.random() < 0.8 else rng.uniform(1.9, 2.6)  # a van now and then
    tint, refl = CAR_COLOURS[rng.integers(len(CAR_COLOURS))]
    m.box((0, 0, 0.35 + 0.3), (L, W, 0.6), "car_paint", tint=tint, refl=refl, top_scale=(0.97, 0.97))
    cab_l = L * rng.uniform(0.45, 0.6) if H < 1.9 else L * 0.8
    cab_x = -0.1 * L if H < 1.9 else -0.05 * L
    # glass cabin tapering to the roof (windscreen and rear window slope), pillars in body colour
    m.box((cab_x, 0, 0.95 + (H - 0.95) / 2), (cab_l, W * 0.92, H - 0.95), "glass", top_scale=(0.7, 0.85),
          top_shift=-0.05)
    m.box((cab_x, 0, H - 0.02), (cab_l * 0.68, W * 0.8, 0.05), "car_paint", tint=tint, refl=refl)
    m.box((cab_x, 0, 1.0), (cab_l, W * 0.94, 0.1), "car_paint", tint=tint, refl=refl)
    for sx in (-0.32 * L, 0.32 * L):
        for sy in (-W / 2, W / 2 - 0.22):
            m.cylinder((sx, sy + 0.11 - 0.11, 0.33), 0.33, 0.22, "rubber", n=8,
                       R=np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0.0]]) @ np.eye(3))
    m.box((L / 2 + 0.01, 0, 0.55), (0.04, W * 0.6, 0.12), "light", refl=0.6)  # headlights / plate
    m.box((-L / 2 - 0.01, 0, 0.6), (0.04, W * 0.8, 0.12), "sign", tint=(0.8, 0.1, 0.1), refl=0.9)  # tail lights
    return m


def pedestrian(rng: np.random.Generator) -> MeshBuilder:
    m = MeshBuilder()
    h = rng.uniform(1.55, 1.9)
    shirt = tuple(rng.uniform(0.05, 0.8, 3))
    for sy in (-0.1, 0.1):
        m.cylinder((0, sy, 0), 0.07, 0.47 * h, "cloth", n=6, tint=(0.1, 0.1, 0.2))
    m.box((0, 0, 0.47 * h + 0.17 * h), (0.22, 0.4, 0.34 * h), "cloth", tint=shirt)
    m.ellipsoid((0, 0, 0.9 * h), (0.1, 0.09, 0.12), "cloth", tint=(0.75, 0.55, 0.45))
    return m


def cyclist(rng: np.random.Generator) -> MeshBuilder:
    m = MeshBuilder()
    R_wheel = np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0.0]])
    for sx in (-0.55, 0.55):
        m.cylinder((sx, 0.02, 0.35), 0.35, 0.04, "rubber", n=12, R=R_wheel)
    m.box((0, 0, 0.6), (1.0, 0.05, 0.05), "metal", tint=tuple(rng.uniform(0.1, 0.9, 3)))
    m.box((-0.1, 0, 1.15), (0.35, 0.35, 0.6), "cloth", tint=tuple(rng.uniform(0.05, 0.9, 3)))
    m.cylinder((-0.15, -0.1, 0.4), 0.06, 0.55, "cloth", n=6)
    m.cylinder((-0.15, 0.1, 0.4), 0.06, 0.55, "cloth", n=6)
    m.ellipsoid((0.0, 0, 1.6), (0.13, 0.12, 0.14), "cloth", tint=(0.2, 0.2, 0.2))
    return m


def tree(m: MeshBuilder, rng: np.random.Generator, x: float, y: float, z0: float) -> None:
    h = rng.uniform(2.5, 5.0)
    m.cylinder((x, y, z0), rng.uniform(0.1, 0.25), h, "bark", n=8)
    r = rng.uniform(1.3, 3.0)
    m.ellipsoid((x, y, z0 + h + r * 0.6), (r, r, r * rng.uniform(0.8, 1.3)), "foliage", rng, 0.35,
                tint=(0.05 + 0.06 * rng.random(), 0.11 + 0.1 * rng.random(), 0.04))


def bush(m: MeshBuilder, rng: np.random.Generator, x: float, y: float, z0: float) -> None:
    r = rng.uniform(0.4, 1.0)
    m.ellipsoid((x, y, z0 + r * 0.6), (r * 1.4, r, r * 0.8), "foliage", rng, 0.4)


def street_lamp(m: MeshBuilder, x: float, y: float, z0: float, side: float) -> None:
    m.cylinder((x, y, z0), 0.08, 7.0, "metal", n=6)
    m.box((x, y - side * 0.8, z0 + 7.0), (0.1, 1.6, 0.1), "metal")
    m.box((x, y - side * 1.5, z0 + 6.9), (0.35, 0.6, 0.15), "light")


def sign(m: MeshBuilder, rng: np.random.Generator, x: float, y: float, z0: float, yaw: float) -> None:
    m.cylinder((x, y, z0), 0.04, 2.4, "metal", n=6)
    if rng.random() < 0.5:
        m.box((x, y, z0 + 2.3), (0.03, 0.7, 0.7), "sign", yaw=yaw, tint=tuple(rng.uniform(0.2, 0.95, 3)))
    else:
        m.cylinder((x, y, z0 + 2.3), 0.35, 0.03, "sign", n=12, tint=(0.9, 0.15, 0.1),
                   R=rot_z(yaw) @ np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0.0]]))


def traffic_light(m: MeshBuilder, x: float, y: float, z0: float, yaw: float) -> None:
    m.cylinder((x, y, z0), 0.1, 3.2, "metal", n=6, tint=(0.2, 0.2, 0.2))
    m.box((x, y, z0 + 3.6), (0.3, 0.35, 0.95), "metal", yaw=yaw, tint=(0.1, 0.1, 0.1), refl=0.1)
    c, s = np.cos(yaw), np.sin(yaw)
    for k, col in enumerate([(0.9, 0.1, 0.1), (0.9, 0.7, 0.1), (0.1, 0.8, 0.2)]):
        m.box((x + 0.16 * c, y + 0.16 * s, z0 + 3.9 - 0.3 * k), (0.04, 0.2, 0.2), "light", yaw=yaw, tint=col)


def hedge(m: MeshBuilder, rng: np.random.Generator, x0: float, x1: float, y: float) -> None:
    """A trimmed hedge: a row of squashed lumpy ellipsoids (reads as foliage, not a wall)."""
    h, d = rng.uniform(0.8, 2.2), rng.uniform(0.6, 1.2)
    for x in np.arange(x0 + 0.6, x1 - 0.3, 1.2):
        m.ellipsoid((x, y, CURB_H + h / 2), (0.8, d / 2, h / 2), "foliage", rng, 0.3)


def fence(m: MeshBuilder, rng: np.random.Generator, x0: float, x1: float, y: float, z0: float) -> None:
    h = rng.uniform(0.9, 1.8)
    mat = "wood" if rng.random() < 0.5 else "metal"
    for x in np.arange(x0, x1, 2.0):
        m.box((x, y, z0 + h / 2), (0.08, 0.08, h), mat)
    m.box(((x0 + x1) / 2, y, z0 + h - 0.1), (x1 - x0, 0.05, 0.1), mat)
    m.box(((x0 + x1) / 2, y, z0 + 0.3), (x1 - x0, 0.05, 0.1), mat)
    if mat == "wood":  # boards
        m.box(((x0 + x1) / 2, y, z0 + h / 2), (x1 - x0, 0.02, h * 0.8), mat)


def building(m: MeshBuilder, rng: np.random.Generator, x0: float, x1: float, y_front: float, depth: float,
             side: float, max_floors: int = 8) -> None:
    """A building between x0 and x1 with its facade at y_front facing the street (side +1: north of street)."""
    width = x1 - x0
    floors = int(rng.integers(1, max_floors))
    floor_h = rng.uniform(2.8, 3.5)
    H = floors * floor_h + rng.uniform(0.3, 1.5)
    brick = rng.random() < 0.4
    mat = "brick" if brick else "plaster"
    tint = None if brick else FACADE_COLOURS[rng.integers(len(FACADE_COLOURS))]
    yc = y_front + side * depth / 2
    m.box(((x0 + x1) / 2, yc, CURB_H + H / 2), (width, depth, H), mat, tint=tint)
    m.box(((x0 + x1) / 2, yc, CURB_H + H + 0.1), (width + 0.3, depth + 0.3, 0.2), "roof")
    f = y_front - side * 0.02  # glass and doors stand 2-6 cm proud of the wall
    win_w, win_h = rng.uniform(0.8, 1.6), rng.uniform(1.1, 1.8)
    n_win = max(1, int(width / rng.uniform(2.2, 3.5)))
    xs = x0 + (np.arange(n_win) + 0.5) * width / n_win
    door_k = int(rng.integers(n_win))
    balconies = rng.random() < 0.35
    shop = rng.random() < 0.4
    for fl in range(floors):
        zb = CURB_H + fl * floor_h
        for k, x in enumerate(xs):
            if fl == 0 and k == door_k:
                m.box((x, f - side * 0.02, zb + 1.1), (1.1, 0.08, 2.2), "wood", tint=tuple(rng.uniform(0.1, 0.5, 3)))
                continue
            if fl == 0 and shop:
                m.box((x, f, zb + 1.4), (width / n_win * 0.85, 0.06, 2.2), "glass")
                continue
            zc = zb + floor_h * 0.55
            m.box((x, f, zc), (win_w, 0.06, win_h), "glass")
            m.box((x, f - side * 0.08, zc - win_h / 2 - 0.05), (win_w + 0.2, 0.2, 0.08), "concrete")  # sill
            if balconies and fl > 0 and k % 2 == 0:
                m.box((x, y_front - side * 0.6, zb + 0.05), (win_w + 1.2, 1.2, 0.15), "concrete")
                m.box((x, y_front - side * 1.17, zb + 0.6), (win_w + 1.2, 0.05, 0.9), "metal", tint=(0.15, 0.15, 0.15))


def _crosswalk(m: MeshBuilder, xc: float, half_w: float, along_x: bool) -> None:
    for s in np.arange(-half_w + 0.5, half_w - 0.3, 1.0):
        if along_x:
            m.box((xc, s, 0.004), (3.0, 0.5, 0.01), "lane_paint")
        else:
            m.box((s, xc, 0.004), (0.5, 3.0, 0.01), "lane_paint")


def make_world(seed: int, length_m: float = 240.0) -> World:
    """A reproducible street scene for ``seed``: one main street along +x with cross streets."""
    rng = np.random.default_rng([int(seed), 0x5157])
    m = MeshBuilder()
    lanes_per_dir = int(rng.choice([1, 1, 2, 2, 3]))
    lane_w = rng.uniform(2.8, 3.6)
    parking = rng.random() < 0.6
    half = lanes_per_dir * lane_w + (2.3 if parking else 0.3)
    sidewalk = rng.uniform(1.5, 4.5)
    narrow = lanes_per_dir == 1 and not parking
    L = length_m
    far = 80.0
    style = STYLES[rng.choice(list(STYLES))]
    # intersections: cross streets at random spacing
    xs_int, x = [], rng.uniform(30, 60)
    while x < L - 20:
        xs_int.append(x)
        x += rng.uniform(50, 110)
    cw = {xi: rng.uniform(4.5, 8.0) for xi in xs_int}
    # ground: main road, cross roads, a big grass/lot plane under everything (slightly lower than the curb)
    m.box((L / 2, 0, -0.1), (L + 2 * far, 2 * half, 0.2), "asphalt")
    for xi in xs_int:
        m.box((xi, 0, -0.1), (2 * cw[xi], 2 * far, 0.2), "asphalt")
    m.box((L / 2, 0, -0.35), (L + 4 * far, 4 * far, 0.6), "grass")  # below the road: seen only far away
    # lane markings
    for k in range(-lanes_per_dir, lanes_per_dir + 1):
        y = k * lane_w
        solid = k == 0 and rng.random() < 0.5 or abs(k) == lanes_per_dir
        seg_x = [(-far, L + far)] if solid else [(a, a + 3.0) for a in np.arange(-far, L + far, 9.0)]
        for a, b in seg_x:
            for lo, hi in _cut(a, b, [(xi - cw[xi], xi + cw[xi]) for xi in xs_int]):
                m.box(((lo + hi) / 2, y, 0.004), (hi - lo, 0.13 if k else 0.15, 0.01), "lane_paint")
    for xi in xs_int:
        _crosswalk(m, xi - cw[xi] - 2.0, half, True)
        _crosswalk(m, xi + cw[xi] + 2.0, half, True)
        m.box((xi - cw[xi] - 0.5, -half / 2, 0.004), (0.4, half, 0.01), "lane_paint")  # stop line
    # sidewalks with curbs, broken by cross streets; per block and side: buildings, park, or open lot
    blocks = _cut(-far, L + far, [(xi - cw[xi] - 0.2, xi + cw[xi] + 0.2) for xi in xs_int])
    for side in (-1.0, 1.0):
        y_curb = side * half
        for a, b in blocks:
            m.box(((a + b) / 2, y_curb + side * 0.1, CURB_H / 2), (b - a, 0.2, CURB_H), "concrete")
            m.box(((a + b) / 2, y_curb + side * (0.2 + sidewalk / 2), CURB_H / 2), (b - a, sidewalk, CURB_H), "paving")
            y_front = y_curb + side * (0.2 + sidewalk)
            lot = "grass" if rng.random() < 0.6 else "paving"
            m.box(((a + b) / 2, y_front + side * far / 2, CURB_H / 2 - 0.01), (b - a, far, CURB_H), lot)
            kind = rng.choice(BLOCK_KINDS, p=style)
            _fill_block(m, rng, a, b, y_front, side, kind)
            _furnish(m, rng, a, b, y_curb + side * 0.6, side)
        for xi in xs_int:  # cross-street sidewalks
            for sx in (-1, 1):
                xw = xi + sx * (cw[xi] + 0.2 + sidewalk / 2)
                m.box((xw, side * (half + far) / 2 + side * half / 2, CURB_H / 2), (sidewalk, far, CURB_H), "paving")
            traffic_light(m, xi - cw[xi] - 0.6, y_curb + side * 0.6, CURB_H, 0.0 if side < 0 else np.pi)
    actors, parked = _traffic(rng, L, half, lane_w, lanes_per_dir, parking, sidewalk, m)
    lanes_y = [-(k + 0.5) * lane_w for k in range(lanes_per_dir)] + [(k + 0.5) * lane_w for k in range(lanes_per_dir)]
    return World(m, actors, L, half, lanes_y, xs_int, int(seed), "narrow" if narrow else "street",
                 {"lane_w": lane_w, "sidewalk": sidewalk, "parking": parking}, np.array(parked).reshape(-1, 2))


def _cut(a: float, b: float, holes: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Interval [a, b] minus the holes."""
    out, lo = [], a
    for h0, h1 in sorted(holes):
        if h1 <= lo or h0 >= b:
            continue
        if h0 > lo:
            out.append((lo, h0))
        lo = max(lo, h1)
    if lo < b:
        out.append((lo, b))
    return out


def _fill_block(m: MeshBuilder, rng, a: float, b: float, y_front: float, side: float, kind: str) -> None:
    if kind in ("buildings", "houses"):
        house = kind == "houses"
        x = a + rng.uniform(0, 2)
        while x < b - 4:
            w = min(rng.uniform(8, 14) if house else rng.uniform(7, 22), b - x)
            if house:
                setback = rng.uniform(4, 14)
            else:
                setback = rng.uniform(0, 0.5) if rng.random() < 0.7 else rng.uniform(2, 6)
            building(m, rng, x, x + w, y_front + side * setback, rng.uniform(8, 15), side, max_floors=3 if house else 8)
            if setback > 1.5:  # a front yard: fence or hedge, a bush or a tree
                if rng.random() < 0.5:
                    fence(m, rng, x, x + w, y_front + side * 0.3, CURB_H)
                else:
                    hedge(m, rng, x, x + w, y_front + side * 0.6)
                if rng.random() < 0.6:
                    (tree if rng.random() < 0.5 else bush)(m, rng, x + rng.uniform(1, w - 1), y_front + side * setback / 2, CURB_H)
            x += w + (rng.uniform(3, 8) if house else (0 if rng.random() < 0.6 else rng.uniform(1, 6)))
    elif kind == "hedge":
        hedge(m, rng, a, b, y_front + side * 0.6)
        for x in np.arange(a + rng.uniform(0, 5), b, rng.uniform(4, 9)):
            tree(m, rng, x, y_front + side * rng.uniform(2, 6), CURB_H)
    else:
        if rng.random() < 0.6:
            fence(m, rng, a, b, y_front + side * 0.3, CURB_H)
        n = int((b - a) / (8 if kind == "park" else 25))
        for _ in range(n):
            tree(m, rng, rng.uniform(a, b), y_front + side * rng.uniform(2, 25), CURB_H)
        for _ in range(n):
            bush(m, rng, rng.uniform(a, b), y_front + side * rng.uniform(1, 20), CURB_H)
        if kind == "open" and rng.random() < 0.5:  # a far building line behind the open lot
            building(m, rng, a + 5, min(b, a + 40), y_front + side * rng.uniform(25, 45), 12, side)


def _furnish(m: MeshBuilder, rng, a: float, b: float, y: float, side: float) -> None:
    lamp0 = rng.uniform(0, 25)
    for x in np.arange(a + lamp0, b, rng.uniform(20, 35)):
        street_lamp(m, x, y, CURB_H, side)
    for x in np.arange(a + rng.uniform(3, 12), b - 2, rng.uniform(8, 18)):
        r = rng.random()
        if r < 0.45:
            tree(m, rng, x, y + side * 0.3, CURB_H)
        elif r < 0.6:
            sign(m, rng, x, y, CURB_H, 0.0 if side < 0 else np.pi)
        elif r < 0.7:
            m.cylinder((x, y, CURB_H), 0.05, rng.uniform(2.5, 4), "metal", n=6)  # bare pole
        elif r < 0.8:
            bush(m, rng, x, y + side * 0.5, CURB_H)


def _traffic(rng, L, half, lane_w, lanes_per_dir, parking, sidewalk, m: MeshBuilder) -> list[Actor]:
    actors, parked = [], []
    if parking:  # parked cars along both curbs, static
        for side in (-1, 1):
            x = rng.uniform(0, 10)
            while x < L:
                if rng.random() < 0.7:
                    c = car(rng)
                    y = side * (half - 1.1)
                    m.extend(c, rot_z(rng.normal(0, 0.03) + (0 if side < 0 else np.pi)), np.array([x, y, 0.0]))
                    parked.append((x, y))
                x += rng.uniform(5.5, 9)
    for _ in range(int(rng.integers(3, 12))):  # moving cars in the lanes
        k = int(rng.integers(lanes_per_dir))
        d = -1 if rng.random() < 0.5 else 1  # d=-1: southern lanes drive +x
        y = d * (k + 0.5) * lane_w
        v = rng.uniform(3, 14) * (1 if d < 0 else -1)
        actors.append(Actor(car(rng), np.array([rng.uniform(0, L), y, 0.0]), 0.0 if v > 0 else np.pi,
                            np.array([v, 0.0, 0.0])))
    for _ in range(int(rng.integers(0, 5))):
        side = rng.choice([-1, 1])
        v = rng.uniform(2, 6) * (1 if side < 0 else -1)
        actors.append(Actor(cyclist(rng), np.array([rng.uniform(0, L), side * (half - (2.8 if parking else 0.8)), 0.0]),
                            0.0 if v > 0 else np.pi, np.array([v, 0.0, 0.0])))
    for _ in range(int(rng.integers(2, 15))):
        side = rng.choice([-1, 1])
        v = rng.uniform(-1.5, 1.5)
        actors.append(Actor(pedestrian(rng), np.array([rng.uniform(0, L), side * (half + 0.2 + rng.uniform(0.4, sidewalk)), CURB_H]),
                            0.0 if v > 0 else np.pi, np.array([v, 0.0, 0.0])))
    return actors, parked
