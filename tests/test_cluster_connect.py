"""``ray_session``: the cluster forms, and the Ray Client retry when its server fails to start.

The retry is about a failure inside Ray's client proxy that cannot be provoked on demand, so
these tests drive ``ray_session`` with a recording stand-in for the ``ray`` module whose
``init`` fails the way Ray Client does (``ConnectionAbortedError``) a chosen number of times.
The real Ray Client path is ``test_cluster.py::test_bags_through_ray_client_equal_the_serial_run``.
"""

from __future__ import annotations

import pytest

from edgeseg.cluster import connect
from edgeseg.errors import InputError


class FlakyRay:
    """Records ``init``/``shutdown`` calls; ``init`` raises ``error`` the first ``failures`` times."""

    def __init__(self, failures: int, error: Exception) -> None:
        self.failures, self.error = failures, error
        self.calls: list[str] = []
        self.connected = False

    def is_initialized(self) -> bool:
        return self.connected

    def init(self, **options) -> None:
        self.calls.append(f"init {options.get('address', 'local')}")
        if self.calls.count(self.calls[-1]) <= self.failures:
            raise self.error
        self.connected = True

    def shutdown(self) -> None:
        self.calls.append("shutdown")
        self.connected = False


@pytest.fixture
def no_wait(monkeypatch):
    waits: list[float] = []
    monkeypatch.setattr(connect.time, "sleep", waits.append)
    return waits


def _use(monkeypatch, ray: FlakyRay) -> FlakyRay:
    monkeypatch.setattr(connect, "import_ray", lambda: ray)
    return ray


ABORTED = ConnectionAbortedError("Initialization failure from server:\nTraceback ...")


def test_ray_client_retries_a_server_that_failed_to_start(monkeypatch, no_wait):
    ray = _use(monkeypatch, FlakyRay(failures=2, error=ABORTED))
    with connect.ray_session("ray://10.0.0.5:10001") as (module, owned):
        assert module is ray and owned and ray.connected
    # Two failed starts, each cleared before the next try; the third connects; closed at the end.
    assert ray.calls == ["init ray://10.0.0.5:10001", "shutdown"] * 2 + [
        "init ray://10.0.0.5:10001", "shutdown"]
    assert no_wait == [connect.CLIENT_RETRY_WAIT_S] * 2


def test_ray_client_gives_up_after_its_attempts_and_says_so(monkeypatch, no_wait):
    ray = _use(monkeypatch, FlakyRay(failures=connect.CLIENT_ATTEMPTS, error=ABORTED))
    with pytest.raises(InputError) as err:
        with connect.ray_session("ray://10.0.0.5:10001"):
            pytest.fail("the session must not open")
    message = str(err.value)
    assert "ray://10.0.0.5:10001" in message and "ConnectionAbortedError" in message
    assert f"({connect.CLIENT_ATTEMPTS} attempts)" in message
    assert "Traceback" not in message  # the first line of Ray's message only
    assert ray.calls.count("init ray://10.0.0.5:10001") == connect.CLIENT_ATTEMPTS
    assert len(no_wait) == connect.CLIENT_ATTEMPTS - 1


@pytest.mark.parametrize("address", ["10.0.0.5:6379", "auto"])
def test_a_gcs_address_is_not_retried(monkeypatch, no_wait, address):
    # Only Ray Client starts a server per driver; a refused GCS address fails at once.
    ray = _use(monkeypatch, FlakyRay(failures=1, error=ConnectionAbortedError("refused")))
    with pytest.raises(InputError, match=rf"--cluster {address}: expected a reachable Ray "
                                         r"cluster, got ConnectionAbortedError: refused$"):
        with connect.ray_session(address):
            pass
    assert ray.calls == [f"init {address}", "shutdown"] and no_wait == []


def test_other_connection_errors_are_not_retried(monkeypatch, no_wait):
    ray = _use(monkeypatch, FlakyRay(failures=1, error=ConnectionError("ray client connection "
                                                                       "timeout")))
    with pytest.raises(InputError, match="ConnectionError: ray client connection timeout$"):
        with connect.ray_session("ray://10.0.0.5:10001"):
            pass
    assert ray.calls == ["init ray://10.0.0.5:10001"] and no_wait == []


def test_a_session_the_caller_opened_is_used_and_left_open(monkeypatch, no_wait):
    ray = _use(monkeypatch, FlakyRay(failures=0, error=ABORTED))
    ray.connected = True
    with connect.ray_session("ray://10.0.0.5:10001") as (_, owned):
        assert not owned
    assert ray.calls == [] and ray.connected


@pytest.mark.parametrize("bad", ["ray://", "10.0.0.5", "http://10.0.0.5:10001", "10.0.0.5:port"])
def test_bad_cluster_forms_are_refused_with_the_forms(bad):
    with pytest.raises(InputError, match="expected local .*ray://HOST:PORT"):
        connect.check_cluster(bad)
