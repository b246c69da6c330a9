"""Flies the Scan baseline's track (strips at most one LoS coverage radius apart, as
`planners/src/scan.rs` lays them) through the Python client and reports, per evaluation seed,
whether the mission completed and, for each node never served (and each `--node`), its LoS views
along the track.

    .venv/bin/python scripts/scan_track_links.py --altitude 65 --episodes 25

Used for docs/RESULTS.md (E1: why Scan completes 1 of 25 missions at 65 m).
"""

import argparse
import math

import numpy as np

import uavdc


def track(side: float, radius: float) -> list[tuple[float, float]]:
    n = math.ceil(side / radius)
    n += n % 2
    lo, hi = 0.5, side - 0.5  # planners' EDGE inset
    pts = []
    for i in range(n):
        y = (i + 0.5) * side / n
        pts += [(lo, y), (hi, y)] if i % 2 == 0 else [(hi, y), (lo, y)]
    return pts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--altitude", type=float, default=65.0)
    ap.add_argument("--episodes", type=int, default=25)
    ap.add_argument("--nodes", type=int, default=25)
    ap.add_argument("--node", type=int, action="append", default=[], help="also report this node's views (repeatable)")
    ap.add_argument("--server", default="target/release/env-server")
    a = ap.parse_args()
    srv = uavdc.LocalServer(a.server).start()
    try:
        g = uavdc.Client(srv.address).create_group(1, autoreset=False, num_nodes=a.nodes, altitude=a.altitude)
        done = 0
        for seed in range(1000000, 1000000 + a.episodes):
            g.reset([seed])
            d = g.describe()
            pts = track(d.area_side, d.coverage_radius)
            v_max, dt = float(d.scenario["max_speed"]), float(d.scenario["flight_time"])
            pos = np.array([d.lanes[0]["x"], d.lanes[0]["y"]])
            k_nodes = len(d.nodes)
            views = []  # (position, los per node)
            i = 0
            while True:
                delta = np.array(pts[i % len(pts)]) - pos
                dist = math.hypot(*delta)
                if dist < 0.05:
                    i += 1
                    continue
                theta = math.atan2(delta[1], delta[0]) % (2 * math.pi)
                r = g.step(np.array([[theta, min(v_max, dist / dt)]], np.float32), want_info=True)
                info = r.infos[0]
                pos = np.array([info["x"], info["y"]])
                views.append((pos, info["los"]))
                if r.terminated[0] or r.truncated[0]:
                    break
            # The observation's c_k: 1 once node k is served (MODEL §4).
            served = r.obs[0][k_nodes : 2 * k_nodes] > 0.5
            done += bool(r.terminated[0])
            print(
                f"seed {seed}: {'completed' if r.terminated[0] else 'missed'} "
                f"(coverage radius {d.coverage_radius:.1f} m, {len(pts) // 2} strips)"
            )
            for k in sorted(set(np.flatnonzero(~served).tolist()) | set(a.node)):
                node = d.nodes[k]
                los = sorted(round(float(np.hypot(*(p - node))), 1) for p, seen in views if seen[k])
                state = "served" if served[k] else "never served"
                print(f"  node {k} at {node.round(1).tolist()} {state}; LoS from {len(los)} steps, nearest {los[:4]} m")
        print(f"altitude {a.altitude:g} m: {done}/{a.episodes} completed")
    finally:
        srv.stop()


if __name__ == "__main__":
    main()
