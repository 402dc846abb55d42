"""While a real campaign runs, every socket of rfca's process tree listens on 127.0.0.1 only, and
a plain Dask client is refused by each of them (the embedded cluster speaks TLS with certificates
only rfca's own client holds)."""
from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest
from distributed.security import Security

from tests.conftest import requires_yade
from tests.unit.test_pool_security import refused

pytestmark = [pytest.mark.engine, requires_yade]

CAMPAIGN = Path(__file__).resolve().parents[1] / "data" / "soak.toml"


def listening_sockets(pid: int) -> set[tuple[str, int]]:
    """(address, port) of every listening socket of process ``pid`` and its descendants."""
    try:
        root = psutil.Process(pid)
        procs = [root, *root.children(recursive=True)]
    except psutil.NoSuchProcess:
        return set()
    found = set()
    for p in procs:
        try:
            found |= {(s.laddr.ip, s.laddr.port) for s in p.net_connections(kind="inet")
                      if s.status == psutil.CONN_LISTEN}
        except psutil.NoSuchProcess:
            pass
    return found


@pytest.mark.timeout(1200)
def test_a_running_campaign_listens_on_the_loopback_only_and_refuses_a_plain_client(tmp_path):
    proc = subprocess.Popen([str(Path(sys.executable).parent / "rfca"), "campaign", str(CAMPAIGN),
                             "--out", str(tmp_path / "out"), "--progress", "quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    seen: set[tuple[str, int]] = set()
    tried: set[int] = set()
    while proc.poll() is None:
        now = listening_sockets(proc.pid)
        seen |= now
        for ip, port in now - {(ip, p) for ip, p in now if p in tried}:
            tried.add(port)
            assert refused(f"tcp://{ip}:{port}"), port
            assert refused(f"tls://{ip}:{port}", security=Security.temporary()), port
        time.sleep(0.5)
    log = proc.stdout.read()
    assert proc.returncode == 0, log[-3000:]
    # the scheduler, and a nanny and a worker per core
    assert len(tried) >= 3
    assert {ip for ip, _ in seen} == {"127.0.0.1"}, seen
