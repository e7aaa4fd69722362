"""Ray, for work spread over cores or machines: ``cyberplayer sweep`` and ``assess --address``.

:func:`ray_session` starts a private Ray on this machine (bound to 127.0.0.1, no
dashboard, its sockets and logs in a temporary folder removed afterwards) or joins a
running cluster; :func:`map_ordered` runs one function over many items as Ray tasks and
returns the results in the items' order, so the outcome does not depend on where or in
which order the tasks ran. An address is checked before anything starts
(:func:`resolve_address`): a bad or unreachable one is one :class:`CyberplayerError` line.

Ray is imported only when used, here and by the sweep driver (:mod:`cyberplayer.app.sweep.run`).
"""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
import socket
import tempfile
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from cyberplayer.core.errors import CyberplayerError, is_decimal
from cyberplayer.core.reaper import reaped

#: Times Ray re-runs a task whose worker process (or node) died.
MAX_RETRIES = 3
#: Seconds to wait for a TCP connection to a cluster's address before refusing it.
CONNECT_TIMEOUT_S = 3.0
#: Ray Client's default port (``ray://HOST`` without a port).
CLIENT_PORT = 10001
#: Object store of a private Ray: results and policies are small.
_LOCAL_OBJECT_STORE_BYTES = 256 * 2**20

_ADDRESS_FORMS = "auto, HOST:PORT (a Ray head's port, e.g. 10.0.0.5:6379) or ray://HOST:PORT"


@dataclass(frozen=True)
class RayInfo:
    """Where the work runs: ``address`` as given (None: a private Ray), the cluster's size."""

    address: str | None
    cpus: float
    nodes: int
    ray_version: str

    def as_dict(self) -> dict[str, Any]:
        return {
            "address": self.address,
            "cpus": self.cpus,
            "nodes": self.nodes,
            "ray": self.ray_version,
        }


def _host_port(text: str, default_port: int | None, address: str) -> tuple[str, int]:
    host, sep, port_text = text.rpartition(":")
    if not sep:
        host, port_text = text, ""
    if not port_text and default_port is not None:
        port_text = str(default_port)
    host = host.strip("[]")
    if not host or not is_decimal(port_text) or not 0 < int(port_text) < 65536:
        raise CyberplayerError(f"--address {address!r}: expected {_ADDRESS_FORMS}")
    return host, int(port_text)


def _probe(host: str, port: int, address: str) -> None:
    """Refuse an address where nothing listens (one line, a few seconds at most)."""
    try:
        with socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S):
            pass
    except OSError as exc:
        why = exc.strerror or type(exc).__name__
        raise CyberplayerError(
            f"--address {address!r}: cannot reach {host}:{port} ({why}); is "
            "the Ray head running (ray start --head)?"
        ) from None


def resolve_address(address: str) -> str:
    """The address to give ``ray.init``, after checking that a cluster listens there.

    Parameters
    ----------
    address : str
        ``"auto"`` (the cluster last started on this machine with ``ray start``),
        ``"HOST:PORT"`` (a head's GCS port) or ``"ray://HOST[:PORT]"`` (Ray Client).

    Raises
    ------
    CyberplayerError
        For another form, or when nothing answers there within :data:`CONNECT_TIMEOUT_S`.
    """
    address = address.strip()
    if address == "auto":
        from ray._private.services import canonicalize_bootstrap_address_or_die

        try:
            found = canonicalize_bootstrap_address_or_die("auto")
        except (ConnectionError, ValueError) as exc:
            why = str(exc).strip().splitlines()[0] if str(exc).strip() else "none found"
            raise CyberplayerError(
                f"--address auto: no Ray cluster found on this machine "
                f"({why}); start one with ray start --head"
            ) from None
        _probe(*_host_port(found, None, address), address)
        return found
    if address.startswith("ray://"):
        _probe(*_host_port(address.removeprefix("ray://"), CLIENT_PORT, address), address)
        return address
    if "://" in address:
        raise CyberplayerError(f"--address {address!r}: expected {_ADDRESS_FORMS}")
    _probe(*_host_port(address, None, address), address)
    return address


def _start_local(num_cpus: int, temp_dir: str) -> None:
    """A private Ray in this process, every port bound to the loopback interface."""
    import ray
    from ray._private import ray_constants

    # On Linux Ray replaces 127.0.0.1 with the machine's address so that other nodes can
    # join; a private Ray has no other nodes, so it binds where only this machine sees it.
    saved = getattr(ray_constants, "ENABLE_RAY_CLUSTER", None)
    with contextlib.suppress(AttributeError):
        ray_constants.ENABLE_RAY_CLUSTER = False
    try:
        ray.init(
            address="local",
            num_cpus=num_cpus,
            include_dashboard=False,
            _node_ip_address="127.0.0.1",
            _temp_dir=temp_dir,
            log_to_driver=False,
            logging_level=logging.WARNING,
            object_store_memory=_LOCAL_OBJECT_STORE_BYTES,
        )
    finally:
        if saved is not None:
            ray_constants.ENABLE_RAY_CLUSTER = saved


def _sigterm_handler() -> Any:
    """The SIGTERM handler now (None off the main thread)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return None
    return signal.getsignal(signal.SIGTERM)


def _restore_sigterm(handler: Any) -> None:
    """Put back the handler ``ray.init`` replaces with its own ``sys.exit``: the command
    line's SIGTERM stops a run like Ctrl-C (status 130, temporary files removed)."""
    import signal

    if handler is not None:
        signal.signal(signal.SIGTERM, handler)


@contextlib.contextmanager
def ray_session(address: str | None = None, *, num_cpus: int | None = None) -> Iterator[RayInfo]:
    """Ray for the block: joined at ``address``, or a private one with ``num_cpus`` CPUs.

    Parameters
    ----------
    address : str, optional
        A running cluster (:func:`resolve_address`); None starts a private Ray on this
        machine (default ``num_cpus``: the machine's cores) and shuts it down afterwards.
        When this process is already connected to Ray, that connection is used as it is.

    Raises
    ------
    CyberplayerError
        When the address is refused or Ray cannot start or join (nothing has started then).
    """
    import ray

    owned, temp_dir = False, None
    saved_env: dict[str, str | None] = {}
    # A private Ray is watched: if this process is killed (kill -9), its processes are
    # killed and its folder removed all the same (core.reaper).
    watcher = contextlib.ExitStack()
    if not ray.is_initialized():
        target = None if address is None else resolve_address(address)
        handler = _sigterm_handler()
        try:
            if target is None:
                temp_dir = tempfile.mkdtemp(prefix="cyberplayer-ray-")
                watcher.enter_context(reaped(temp_dir))
                saved_env = _private_token(temp_dir)
                _start_local(num_cpus or os.cpu_count() or 1, temp_dir)
            else:
                ray.init(address=target, log_to_driver=False, logging_level=logging.WARNING)
        except BaseException as exc:
            with contextlib.suppress(Exception):
                ray.shutdown()
            _restore_env(saved_env)
            if temp_dir is not None:
                shutil.rmtree(temp_dir, ignore_errors=True)
            watcher.close()
            if not isinstance(exc, Exception):
                raise
            where = "start a local Ray" if target is None else f"join the Ray cluster at {address}"
            why = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            raise CyberplayerError(f"cannot {where}: {why}") from None
        finally:
            _restore_sigterm(handler)
        owned = True
    try:
        resources = ray.cluster_resources()
        yield RayInfo(
            address,
            float(resources.get("CPU", 0.0)),
            sum(1 for n in ray.nodes() if n.get("Alive")),
            ray.__version__,
        )
    finally:
        if owned:
            ray.shutdown()
            _restore_env(saved_env)
            if temp_dir is not None:
                shutil.rmtree(temp_dir, ignore_errors=True)
            watcher.close()


#: The environment variables by which Ray finds its authentication token.
_TOKEN_VARS = ("RAY_AUTH_TOKEN", "RAY_AUTH_TOKEN_PATH")


def _private_token(temp_dir: str) -> dict[str, str | None]:
    """A private Ray's authentication token in a file of its temporary folder (removed
    with it), named by ``RAY_AUTH_TOKEN_PATH`` for this process and the Ray processes it
    starts: Ray would otherwise write ``~/.ray/auth_token``, outside every folder of the
    run. A token the user gave (either variable) is left as it is. Returns the variables'
    earlier values, for :func:`_restore_env`."""
    import secrets

    if any(os.environ.get(name) for name in _TOKEN_VARS):
        return {}
    saved = {name: os.environ.get(name) for name in _TOKEN_VARS}
    path = os.path.join(temp_dir, "auth_token")
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(secrets.token_hex(32))
    os.environ["RAY_AUTH_TOKEN_PATH"] = path
    _forget_token()
    return saved


def _restore_env(saved: dict[str, str | None]) -> None:
    """The token variables as they were before :func:`_private_token`; Ray then reads its
    token again (a later session of this process joins a cluster with its own)."""
    for name, value in saved.items():
        if value is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = value
    if saved:
        _forget_token()


def _forget_token() -> None:
    """Make Ray read its token again: it keeps the first one it read in a process."""
    import importlib

    raylet = importlib.import_module("ray._raylet")
    loader = getattr(raylet, "AuthenticationTokenLoader", None)  # None: no token auth
    if loader is not None:
        loader.instance().reset_cache()


def _call(fn: Callable[[Any, Any], Any], shared: Any, item: Any) -> Any:
    """The body of every task of :func:`map_ordered` (``shared`` arrives dereferenced)."""
    return fn(shared, item)


def map_ordered(
    fn: Callable[[Any, Any], Any],
    shared: Any,
    items: Sequence[Any],
    *,
    on_done: Callable[[int], None] | None = None,
) -> list[Any]:
    """``[fn(shared, item) for item in items]``, each call a Ray task of one CPU.

    ``shared`` goes to the object store once. ``fn`` must be a module-level function of
    an installed package (every node imports it). A task whose worker dies is re-run up
    to :data:`MAX_RETRIES` times. ``on_done`` is called with the number of results
    collected so far, in order. Needs a Ray connection (:func:`ray_session`).
    """
    import ray

    task = ray.remote(num_cpus=1, max_retries=MAX_RETRIES)(_call)
    ref = ray.put(shared)
    refs = [task.remote(fn, ref, item) for item in items]
    out: list[Any] = []
    try:
        for r in refs:
            out.append(ray.get(r))
            if on_done is not None:
                on_done(len(out))
    except BaseException:
        for r in refs[len(out) :]:
            with contextlib.suppress(Exception):
                ray.cancel(r, force=True)
        raise
    return out
