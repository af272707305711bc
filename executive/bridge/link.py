"""Opening zenoh sessions for the bridge: explicit endpoints, no multicast scouting by default.

Multicast scouting connects every peer it finds, which in containers and CI collides or fails,
and on a cell connects an executive to robots it was never meant to drive. So the bridge opens
peer sessions with scouting off and explicit endpoints: the robot side listens, the executive
connects (``tcp/127.0.0.1:7447`` by default). A zenoh configuration file (``--zenoh-config``)
replaces all of that, for routers, TLS or access control (docs/protocol.md).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable

import zenoh
from zenoh.handlers import Callback

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


def on_zenoh_thread(callback: Callable[[Any], None]) -> Callback:
    """``callback`` as a zenoh handler that runs on zenoh's receiving thread itself.

    A plain Python callable given to zenoh-python runs on a Python thread of its own, fed through
    a channel: one more thread wake-up per message (tens of microseconds, more on a busy or idle
    machine). The bridge's callbacks only store and return (a payload in a :class:`Latest`, a
    query in the control loop's queue, a heartbeat's time), so they run where the message
    arrives. Never give it a callback that blocks or calls back into zenoh and waits.
    """
    return Callback(callback, indirect=False)


class LinkError(RuntimeError):
    """A zenoh session that cannot be opened (bad endpoint, port taken, bad config file)."""


def config(listen: list[str] | tuple[str, ...] = (), connect: list[str] | tuple[str, ...] = (), file: str | Path | None = None) -> zenoh.Config:
    """A peer configuration listening on ``listen`` and connecting to ``connect``.

    With ``file`` the zenoh configuration file is taken as it is, and only endpoints given
    here are added to it.
    """
    if file is not None:
        try:
            conf = zenoh.Config.from_file(str(file))
        except Exception as e:  # zenoh reports parse errors as its own exception type
            raise LinkError(f"zenoh config {file}: {e}") from e
    else:
        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("scouting/gossip/enabled", "false")
    try:
        if listen:
            conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
        if connect:
            conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    except Exception as e:
        raise LinkError(f"zenoh endpoints {list(listen) + list(connect)}: {e}") from e
    return conf


def open_session(listen: list[str] | tuple[str, ...] = (), connect: list[str] | tuple[str, ...] = (), file: str | Path | None = None) -> zenoh.Session:
    """An open session (close it explicitly: interpreter-exit finalizers can hang)."""
    conf = config(listen, connect, file)
    try:
        return zenoh.open(conf)
    except Exception as e:
        where = ", ".join([f"listen {e_}" for e_ in listen] + [f"connect {e_}" for e_ in connect]) or "default endpoints"
        raise LinkError(f"cannot open a zenoh session ({where}): {e}") from e
