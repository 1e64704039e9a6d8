"""The Ray session behind ``--cluster``: ``local``, ``auto``, ``ray://HOST:PORT`` or ``HOST:PORT``.

Ray is the ``[cluster]`` extra and is imported here only, when a cluster is asked for.
"""

from __future__ import annotations

import contextlib
import logging
import re
import signal
import threading
import time
from collections.abc import Iterator
from typing import Any

from edgeseg.errors import InputError

# Ray Client's proxy starts one server per driver; that start can fail transiently
# ("ConnectionAbortedError: Initialization failure from server", a start-up race inside Ray,
# seen in 1 of 3 clean CI runs). A new connection gets a new server, so ray:// retries.
CLIENT_ATTEMPTS = 3
CLIENT_RETRY_WAIT_S = 2.0
log = logging.getLogger(__name__)

CLUSTER_HELP = ("local (start a Ray cluster on this machine), auto (the running cluster: "
                "RAY_ADDRESS or `ray start` here), ray://HOST:PORT (Ray Client) or HOST:PORT "
                "(the head's GCS address)")


def import_ray() -> Any:
    """The ``ray`` module, or an ``InputError`` saying how to install it."""
    try:
        import ray
    except ImportError:
        raise InputError("--cluster: expected Ray to be installed (pip install "
                         "'edgeseg[cluster]'), got no module named ray") from None
    return ray


def check_cluster(cluster: str) -> str:
    """``cluster`` if it is one of the forms of ``CLUSTER_HELP``, else an ``InputError``."""
    if cluster in ("local", "auto") or re.fullmatch(r"(ray://)?[\w.\-\[\]:]+:\d+", cluster):
        return cluster
    raise InputError(f"--cluster: expected {CLUSTER_HELP}, got {cluster!r}")


@contextlib.contextmanager
def ray_session(cluster: str, *, workers: int | None = None) -> Iterator[tuple[Any, bool]]:
    """Connect to (or start) the cluster; yields ``(ray module, owned)``, disconnects at the
    end. owned: this call opened the session (and will close it), so ending it early ends the
    job's tasks too.

    workers: CPUs of a ``local`` cluster, i.e. how many tasks run at once (default: every
    core). A process already connected (``ray.init`` called by the caller, e.g. a test or a
    notebook) keeps its session: it is used as it is and left open.
    """
    check_cluster(cluster)
    ray = import_ray()
    if ray.is_initialized():
        yield ray, False
        return
    options: dict[str, Any] = {"logging_level": logging.WARNING, "log_to_driver": True}
    if cluster == "local":
        options.update(num_cpus=workers, include_dashboard=False)
    else:
        if workers is not None:
            raise InputError(f"--workers: expected it only with --cluster local (an existing "
                             f"cluster has its own workers), got --cluster {cluster}")
        options["address"] = cluster
    attempts = CLIENT_ATTEMPTS if cluster.startswith("ray://") else 1
    for attempt in range(1, attempts + 1):
        try:
            # ray.init replaces the SIGTERM handler with sys.exit(15), which would skip the
            # Ctrl-C cleanup every edgeseg command gives SIGTERM (edgeseg.cli.main).
            with _keep_sigterm_handler():
                ray.init(**options)
            break
        except ConnectionAbortedError as err:  # the client server did not start: a new one may
            ray.shutdown()  # drop the half-made client connection before the next try
            if attempt == attempts:
                raise _unreachable(cluster, err, attempts) from None
            log.warning("--cluster %s: the Ray Client server did not start (%s); attempt %d of "
                        "%d in %.0f s", cluster, _first_line(err), attempt + 1, attempts,
                        CLIENT_RETRY_WAIT_S)
            time.sleep(CLIENT_RETRY_WAIT_S)
        except (ConnectionError, RuntimeError, ValueError) as err:
            raise _unreachable(cluster, err, attempt) from None
    try:
        yield ray, True
    finally:
        ray.shutdown()


@contextlib.contextmanager
def _keep_sigterm_handler() -> Iterator[None]:
    """The SIGTERM handler as it was before the block (main thread only: elsewhere Python
    cannot set handlers and Ray sets none)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    before = signal.getsignal(signal.SIGTERM)
    try:
        yield
    finally:
        if before is not None:
            signal.signal(signal.SIGTERM, before)


def _first_line(err: BaseException) -> str:
    return str(err).splitlines()[0] if str(err) else ""


def _unreachable(cluster: str, err: BaseException, attempts: int) -> InputError:
    tries = f" ({attempts} attempts)" if attempts > 1 else ""
    return InputError(f"--cluster {cluster}: expected a reachable Ray cluster, got "
                      f"{type(err).__name__}: {_first_line(err)}{tries}")
