"""The embedded Dask cluster accepts only rfca's own client: TLS with certificates made in memory
for it, every socket on 127.0.0.1, no HTTP server unless the dashboard is asked for."""
from __future__ import annotations

import os
import subprocess
import sys

import psutil
import pytest
from distributed import Client
from distributed.security import Security

from rfca.executor import RunPool


def listening(pid: int) -> list[tuple[str, int]]:
    """(address, port) of every socket listening in process ``pid`` and its children."""
    root = psutil.Process(pid)
    return [(s.laddr.ip, s.laddr.port) for p in (root, *root.children(recursive=True))
            for s in p.net_connections(kind="inet") if s.status == psutil.CONN_LISTEN]


def refused(address: str, **client_args) -> bool:
    try:
        Client(address, timeout="5s", **client_args).close()
    except (OSError, TypeError):   # the handshake fails; TypeError: tls:// without a context
        return True
    return False


@pytest.fixture(scope="module")
def pool():
    with RunPool(workers=1) as pool:
        pool.client()
        yield pool


def test_rfca_s_own_client_runs_tasks_on_the_embedded_cluster(pool):
    assert pool.client().submit(sum, [1, 2, 3]).result() == 6


@pytest.mark.parametrize("scheme, client_args", [
    ("tcp://", {}), ("tls://", {}), ("tls://", {"security": Security.temporary()})],
    ids=["plain tcp", "tls without a certificate", "tls with another certificate"])
def test_a_client_without_the_pool_s_certificate_is_refused(pool, scheme, client_args):
    address = pool.client().scheduler.address
    assert address.startswith("tls://127.0.0.1:")
    assert refused(address.replace("tls://", scheme), **client_args)


def test_every_socket_is_tls_on_the_loopback_and_none_serves_http(pool):
    sockets = listening(os.getpid())
    info = pool.client().scheduler_info()
    addresses = [info["address"], *info["workers"], *(w["nanny"] for w in info["workers"].values())]
    assert all(a.startswith("tls://127.0.0.1:") for a in addresses)
    ports = {int(a.rsplit(":", 1)[1]) for a in addresses}
    assert {ip for ip, _ in sockets} == {"127.0.0.1"}
    assert {port for _, port in sockets} == ports   # the scheduler, the nanny, the worker
    assert "dashboard" not in info["services"]
    assert all(not w["services"] for w in info["workers"].values())


DASHBOARD = """
from rfca.executor import RunPool
with RunPool(workers=1, dashboard=True) as pool:
    print(pool.client().dashboard_link)
    print("dashboard" in pool.client().scheduler_info()["services"])
"""


def test_the_dashboard_is_served_on_the_loopback_only_when_asked_for():
    # in a process of its own: a cluster started beside this module's, after its refused
    # clients, once found its IO loop not started within distributed's 10 s
    run = subprocess.run([sys.executable, "-c", DASHBOARD], capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    link, served = run.stdout.split()
    assert link.startswith("http://127.0.0.1:") and served == "True"


def test_a_tls_scheduler_without_dask_s_tls_configuration_is_refused_before_connecting(capsys):
    import dask

    from rfca.errors import InputError
    from rfca.executor import external_security
    with pytest.raises(InputError, match="--scheduler.*distributed.comm.tls.ca-file"):
        external_security("tls://127.0.0.1:8786")
    with dask.config.set({"distributed.comm.tls.ca-file": "ca.pem",
                          "distributed.comm.tls.client.cert": "client.pem",
                          "distributed.comm.tls.client.key": "client-key.pem"}):
        assert external_security("tls://127.0.0.1:8786").tls_ca_file == "ca.pem"
    external_security("tcp://127.0.0.1:8786")
    assert "not authenticated" in capsys.readouterr().err
