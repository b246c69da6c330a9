#!/usr/bin/env python3
"""Steps per second through the Python client, next to the raw gRPC round trip.

    python benchmarks/bench_client.py                # starts ../target/{release,debug}/env-server
    python benchmarks/bench_client.py --addr HOST:PORT
    python benchmarks/bench_client.py --quick        # a few hundred calls each (the test suite)

Rows (all against the same server, in one run):
  raw Ping (Session stream)     an empty Ping/Pong on a bare Session stream, generated stub only
  raw unary Step, 1 lane        a pre-built StepRequest sent with the generated stub
  Group.step, 1 lane            uavdc.Group.step over the Session stream / unary
  UavdcEnv.step                 the gymnasium env (want_info, 1 lane)
  raw unary Step, 64 lanes      a pre-built 64-lane StepRequest
  UavdcVectorEnv.step, 64 lanes the vector env (Session stream); lane-steps/s = 64 x calls/s
  2 x UavdcVectorEnv.step       two vector envs on one stream, stepped one after the other
  2 x step_async/step_wait      the same two, both steps in flight before either is awaited
"""

from __future__ import annotations

import argparse
import os
import platform
import queue
import sys
import time

import grpc
import numpy as np

import uavdc
from uavdc._proto.uavdc.v1 import env_pb2 as pb
from uavdc._proto.uavdc.v1 import env_pb2_grpc as pb_grpc


def timed(fn, n: int, warmup: int) -> float:
    """Calls per second of fn() over n calls, after warmup calls."""
    for _ in range(warmup):
        fn()
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return n / (time.perf_counter() - t0)


def raw_session_ping(channel: grpc.Channel):
    """A bare Session stream: returns (ping_fn, close_fn)."""
    stub = pb_grpc.EnvStub(channel)
    q: queue.SimpleQueue = queue.SimpleQueue()
    responses = stub.Session(iter(q.get, None))
    req = pb.SessionRequest(id=1, ping=pb.Ping())

    def ping():
        q.put(req)
        r = next(responses)
        assert r.WhichOneof("kind") == "pong"

    def close():
        q.put(None)
        responses.cancel()

    return ping, close


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--addr", help="server address host:port (default: start the env-server binary)")
    ap.add_argument("--server", help="env-server binary to start (default: $UAVDC_ENV_SERVER or ../target/...)")
    ap.add_argument("--quick", action="store_true", help="few iterations (smoke test)")
    ap.add_argument("--num-nodes", type=int, default=25, help="K (default 25)")
    ap.add_argument("--lanes", type=int, default=64, help="lanes of the vector env (default 64)")
    args = ap.parse_args(argv)

    n1, nv, warm = (300, 60, 20) if args.quick else (5000, 1000, 200)
    srv = None
    addr = args.addr
    if addr is None:
        srv = uavdc.LocalServer(args.server).start()
        addr = srv.address
    rows: list[tuple[str, float, float]] = []  # (name, calls/s, lane-steps/s)
    try:
        k = args.num_nodes
        channel = grpc.insecure_channel(addr)
        grpc.channel_ready_future(channel).result(timeout=30)
        stub = pb_grpc.EnvStub(channel)

        ping, close_ping = raw_session_ping(channel)
        r = timed(ping, n1, warm)
        close_ping()
        rows.append(("raw Ping (Session stream)", r, float("nan")))

        with uavdc.Client(addr) as sess, uavdc.Client(addr, use_session=False) as unary:
            # Raw unary Step on a 1-lane group (SAME_STEP autoreset, so it never stops).
            g1u = unary.create_group(num_lanes=1, num_nodes=k)
            g1u.reset([1])
            req1 = pb.StepRequest(group_id=g1u.id, actions=[0.7, 20.0])
            r = timed(lambda: stub.Step(req1), n1, warm)
            rows.append(("raw unary Step, 1 lane", r, r))

            a1 = np.array([[0.7, 20.0]], dtype=np.float32)
            r = timed(lambda: g1u.step(a1), n1, warm)
            rows.append(("Group.step, 1 lane (unary)", r, r))
            g1s = sess.create_group(num_lanes=1, num_nodes=k)
            g1s.reset([1])
            r = timed(lambda: g1s.step(a1), n1, warm)
            rows.append(("Group.step, 1 lane (Session)", r, r))

            env = uavdc.UavdcEnv(client=sess, num_nodes=k, max_steps=100_000)  # never ends within the run
            env.reset(seed=1)
            a = np.array([0.7, 20.0], dtype=np.float32)
            r = timed(lambda: env.step(a), n1, warm)
            rows.append(("UavdcEnv.step (Session, info)", r, r))
            env.close()

            L = args.lanes
            gvu = unary.create_group(num_lanes=L, num_nodes=k)
            gvu.reset(0)
            acts = np.tile(np.array([0.7, 20.0], dtype=np.float32), (L, 1))
            reqv = pb.StepRequest(group_id=gvu.id, actions=acts.ravel().tolist())
            r = timed(lambda: stub.Step(reqv), nv, warm)
            rows.append((f"raw unary Step, {L} lanes", r, r * L))

            venv = uavdc.UavdcVectorEnv(L, client=sess, num_nodes=k)
            venv.reset(seed=0)
            r = timed(lambda: venv.step(acts), nv, warm)
            rows.append((f"UavdcVectorEnv.step, {L} lanes", r, r * L))
            # Two vector envs on one Session stream: one after the other, then pipelined (both
            # steps in flight before either is awaited).
            other = uavdc.UavdcVectorEnv(L, client=sess, num_nodes=k)
            other.reset(seed=1)

            def both_in_turn():
                venv.step(acts)
                other.step(acts)

            def both_pipelined():
                venv.step_async(acts)
                other.step_async(acts)
                venv.step_wait()
                other.step_wait()

            r = timed(both_in_turn, nv, warm)
            rows.append((f"2 x UavdcVectorEnv.step, {L} lanes", 2 * r, 2 * r * L))
            r = timed(both_pipelined, nv, warm)
            rows.append((f"2 x step_async/step_wait, {L} lanes", 2 * r, 2 * r * L))
            other.close()
            venv.close()
        channel.close()
    finally:
        if srv is not None:
            srv.stop()
            srv.cleanup()

    print(f"uavdc client benchmark: K = {args.num_nodes}, server {addr}, {'quick' if args.quick else 'full'} run")
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"grpcio {grpc.__version__}"
    )
    print(f"{'path':<36} {'calls/s':>10} {'us/call':>9} {'lane-steps/s':>13}")
    for name, cps, lps in rows:
        lane = "" if lps != lps else f"{lps:13.0f}"  # NaN: not a step
        print(f"{name:<36} {cps:10.0f} {1e6 / cps:9.1f} {lane:>13}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
