#!/usr/bin/env python3
r"""Held-out scenarios for the safety layer: configs written the way a user writes them
(only [run], [reference], [initial], sometimes [plant], and the obstacles; every other
key takes the code's defaults), drawn by a generator that shares no code with
`lab suite`'s (lab/src/suite/gen.rs), with other distributions: obstacle radii 0.1 to
0.9 m placed up to 1.2 m off the path, reference speeds 0.3 to 2.2 m/s, robot limits
v_max 2 to 4 m/s and w_max 1 to 3 rad/s in 30 % of the cases, sensor noise on in
20 %, any of the four controllers. The suite runs them as its shipped configs and
decides blockedness and stalls as for its own:

    python3 docs/holdout/gen.py SEED N DIR
    cargo run --release --bin lab -- suite --count 0 --configs DIR --only shipped \
        --no-timing --out DIR/suite

(add --skip-invalid to run the others when the loader refuses a draw, as it does
seed 7's h0184; README, "Held-out scenarios"). Below about 1.74 rad/s of w_max the
look-ahead 0.03 m cannot reject eq. 83's sideways slip; these configs leave
cbf.lookahead_m out, so they get the lever that can (CbfConfig::default_lookahead_m).
"""
import math
import os
import random
import sys


def position(ref, t):
    """The reference's position at t, as asmc-cbf's reference.rs computes it (the
    waypoints without their corner blends, which only matters for placing obstacles)."""
    k = ref["kind"]
    if k == "ellipse":
        (cx, cy), (a, b), w, ph = ref["c"], ref["ax"], ref["w"], ref["ph"]
        return cx + a * math.cos(w * t + ph), cy + b * math.sin(w * t + ph)
    if k == "line":
        vx, vy = ref["v"]
        return vx * t, vy * t
    if k == "figure_eight":
        (a, b), w = ref["amp"], ref["w"]
        return a * math.sin(w * t), b * math.sin(2 * w * t)
    d = ref["speed"] * t
    pts = ref["pts"]
    for (x0, y0), (x1, y1) in zip(pts, pts[1:]):
        seg = math.hypot(x1 - x0, y1 - y0)
        if d <= seg:
            f = d / seg
            return x0 + f * (x1 - x0), y0 + f * (y1 - y0)
        d -= seg
    return pts[-1]


def reference(rng):
    """(ref, its [reference] table, run duration)."""
    kind = rng.choice(["ellipse", "line", "figure_eight", "waypoints"])
    dur = rng.uniform(8, 25)
    if kind == "ellipse":
        a, b = rng.uniform(1.5, 6), rng.uniform(1.5, 6)
        w = rng.uniform(0.4, 2.2) / ((a + b) / 2) * rng.choice([1, -1])
        c, ph = (rng.uniform(-3, 3), rng.uniform(-3, 3)), rng.uniform(-3, 3)
        ref = dict(kind=kind, c=c, ax=(a, b), w=w, ph=ph)
        txt = (f'kind = "ellipse"\ncenter_m = [{c[0]:.3f}, {c[1]:.3f}]\n'
               f"semi_axes_m = [{a:.3f}, {b:.3f}]\nomega_radps = {w:.4f}\nphase_rad = {ph:.3f}\n")
    elif kind == "line":
        sp, ang = rng.uniform(0.3, 2.0), rng.uniform(-math.pi, math.pi)
        ref = dict(kind=kind, v=(sp * math.cos(ang), sp * math.sin(ang)))
        txt = f'kind = "line"\nvelocity_mps = [{ref["v"][0]:.4f}, {ref["v"][1]:.4f}]\n'
    elif kind == "figure_eight":
        a, b, w = rng.uniform(2, 5), rng.uniform(1, 3), rng.uniform(0.15, 0.4)
        ref = dict(kind=kind, amp=(a, b), w=w)
        txt = f'kind = "figure_eight"\namplitude_m = [{a:.3f}, {b:.3f}]\nomega_radps = {w:.4f}\n'
    else:
        pts, ang = [(0.0, 0.0)], rng.uniform(-math.pi, math.pi)
        for _ in range(rng.randint(2, 5)):
            ang += rng.uniform(-1.8, 1.8)
            seg = rng.uniform(1.5, 5)
            pts.append((pts[-1][0] + seg * math.cos(ang), pts[-1][1] + seg * math.sin(ang)))
        sp = rng.uniform(0.4, 1.6)
        ref = dict(kind=kind, pts=pts, speed=sp)
        length = sum(math.hypot(x1 - x0, y1 - y0) for (x0, y0), (x1, y1) in zip(pts, pts[1:]))
        dur = min(dur, length / sp + 2)
        txt = ('kind = "waypoints"\npoints_m = ['
               + ", ".join(f"[{x:.3f}, {y:.3f}]" for x, y in pts)
               + f"]\nspeed_mps = {sp:.3f}\n")
    return ref, txt, dur


def scenario(seed, i):
    rng = random.Random(f"{seed}-{i}")
    ref, ref_txt, dur = reference(rng)
    start = position(ref, 0.0)
    obstacles = []
    for _ in range(rng.randint(1, 14)):
        for _attempt in range(50):
            px, py = position(ref, rng.uniform(1.0, dur))
            r, off, ang = rng.uniform(0.1, 0.9), rng.uniform(-1.2, 1.2), rng.uniform(-math.pi, math.pi)
            cx, cy = px + off * math.cos(ang), py + off * math.sin(ang)
            # clear of the start by 0.6 m, so the start is not refused
            if math.hypot(cx - start[0], cy - start[1]) > r + 0.6:
                obstacles.append((cx, cy, r))
                break
    offset = [0.0, 0.0, 0.0]
    if rng.random() < 0.3:
        offset = [rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-math.pi, math.pi)]
    plant = ""
    if rng.random() < 0.3:
        plant = f"[plant]\nv_max_mps = {rng.uniform(2.0, 4.0):.2f}\nw_max_radps = {rng.uniform(1.0, 3.0):.2f}\n"
    if rng.random() < 0.2:
        plant += ("" if plant else "[plant]\n") + "[plant.noise]\nenabled = true\n"
    controller = rng.choice(["asmc", "asmc", "pd", "backstepping", "mpc"])
    text = (f'# held-out scenario {i} of seed {seed} (docs/holdout/gen.py)\n[run]\n'
            f'name = "holdout-{seed}-{i}"\nduration_s = {dur:.2f}\ncontroller = "{controller}"\n'
            f"seed = {i + 1}\n\n[reference]\n{ref_txt}\n"
            f"[initial]\noffset = [{offset[0]:.3f}, {offset[1]:.3f}, {offset[2]:.3f}]\n\n{plant}\n")
    for cx, cy, r in obstacles:
        text += f"[[obstacles]]\ncenter_m = [{cx:.3f}, {cy:.3f}]\nradius_m = {r:.3f}\n\n"
    return text


def main():
    if len(sys.argv) != 4:
        sys.exit(__doc__)
    seed, n, out = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
    os.makedirs(out, exist_ok=True)
    for i in range(n):
        with open(os.path.join(out, f"h{i:04d}.toml"), "w") as f:
            f.write(scenario(seed, i))


if __name__ == "__main__":
    main()
