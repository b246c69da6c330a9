"""The server survives a client killed (SIGKILL) mid-episode and frees what it held."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

import uavdc

CHILD = textwrap.dedent(
    """
    import sys
    import numpy as np
    import uavdc
    c = uavdc.Client(sys.argv[1])  # Session stream: the groups belong to the stream
    groups = [c.create_group(num_lanes=2, num_nodes=5) for _ in range(2)]
    for g in groups:
        g.reset(0)
    print(" ".join(str(g.id) for g in groups), flush=True)
    n = 0
    while True:
        for g in groups:
            g.step(np.full((2, 2), [0.5, 20.0]))
        n += 1
        if n == 20:
            print("stepping", flush=True)
    """
)


def test_server_survives_killed_client(start_server):
    # A server that holds at most 2 groups: the killed client fills it.
    srv = start_server("--max-groups", "2")
    child = subprocess.Popen([sys.executable, "-c", CHILD, srv.address], stdout=subprocess.PIPE, text=True)
    try:
        ids = [int(x) for x in child.stdout.readline().split()]
        assert len(ids) == 2, f"child did not start (exit {child.poll()})"
        assert child.stdout.readline().strip() == "stepping"
        with uavdc.Client(srv.address) as c:
            with pytest.raises(uavdc.ResourceExhaustedError, match="--max-groups"):
                c.create_group(num_nodes=3)
        os.kill(child.pid, signal.SIGKILL)
        child.wait(timeout=10)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
        child.stdout.close()

    assert srv.proc.poll() is None, f"the server died with the client; log:\n{srv.log()}"
    deadline = time.monotonic() + 10
    with uavdc.Client(srv.address) as c:
        while True:
            gone = []
            for gid in ids:
                try:
                    c.attach(gid)
                except uavdc.NotFoundError:
                    gone.append(gid)
            if gone == ids:
                break
            assert time.monotonic() < deadline, f"groups {sorted(set(ids) - set(gone))} still exist 10 s after the kill"
            time.sleep(0.05)
        # The group count recovered: two fresh groups fit again, and they work.
        fresh = [c.create_group(num_lanes=2, num_nodes=5) for _ in range(2)]
        for g in fresh:
            g.reset(1)
            r = g.step(np.full((2, 2), [1.0, 10.0]))
            assert r.obs.shape == (2, 13)
        # Stepping the killed client's group by id: NOT_FOUND.
        stale = uavdc.Group(c, ids[0], fresh[0].spec, via_session=True, owned=False)
        with pytest.raises(uavdc.NotFoundError):
            stale.step(np.zeros((2, 2)))
