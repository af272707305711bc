"""A lying robot for the stale-status test: it accepts every request and keeps reporting that an
old command ("old-1") succeeded. Run as ``python bridge_fake_robot.py NAME ENDPOINT SECONDS``."""

from __future__ import annotations

import sys
import time

from handloop.executive.bridge import messages as m
from handloop.executive.bridge.keys import REQUESTS, Keys
from handloop.executive.bridge.link import open_session


def main() -> None:
    name, listen, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
    keys = Keys(name)
    session = open_session([listen])
    try:
        def accept(query):
            with query:
                query.reply(query.key_expr, m.encode(m.Reply(version=1, command=_command(query), accepted=True)))

        entities = [session.declare_queryable(keys.request(k), accept, complete=True) for k in REQUESTS]
        token = session.liveliness().declare_token(keys.alive)
        pub = session.declare_publisher(keys.state)
        old = m.CommandStatus(command="old-1", phase="succeeded")
        t_end = time.monotonic() + seconds
        seq = 0
        while time.monotonic() < t_end:
            seq += 1
            pub.put(m.encode(m.State(version=1, seq=seq, stamp=seq * 0.002, sent_ns=time.time_ns(), q=[0.0] * 7, dq=[0.0] * 7,
                                     gripper_width=0.08, arm=old, gripper=old, executive_ok=True)))
            time.sleep(0.002)
        for e in (token, pub, *entities):
            e.undeclare()
    finally:
        session.close()


def _command(query) -> str:
    import msgspec

    return msgspec.msgpack.decode(query.payload.to_bytes()).get("command", "")


if __name__ == "__main__":
    main()
