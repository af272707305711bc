"""``handloop task``: a small supervisor: submit tasks to ``handloop serve``, follow, cancel, pause and resume them.

``submit --wait --json`` prints the final state as one JSON object (``task_id``, ``result``:
success, failure, rejected or cancelled, ``reason``, ``steps``, and every state update seen), so
scripts can use it; the exit code is 0 only for success. docs/protocol.md is the protocol.
"""

from __future__ import annotations

import argparse
import json
import queue
import sys
import time
import uuid

from handloop.cli.errors import CommandError, UsageError

NAME = "task"
HELP = "supervise robot NAME's executive: submit, cancel, pause, resume, status, watch, list tasks"

ACTIONS = ("submit", "cancel", "pause", "resume", "status", "watch", "list")
QUIET_S = 3.0  # with --wait: ask for the state when none arrived for this long


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from handloop.service.server import DEFAULT_ENDPOINT

    which = parser.add_subparsers(dest="task_command", required=True, metavar="{" + ",".join(ACTIONS) + "}")
    for action in ACTIONS:
        p = which.add_parser(action, help=_HELP[action])
        p.add_argument("--robot", required=True, metavar="NAME", help="the robot whose executive to talk to")
        p.add_argument("--zenoh-config", metavar="FILE", help="a zenoh configuration file (json5); replaces the defaults below")
        p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                       help=f"zenoh endpoint of the executive (repeatable; default {DEFAULT_ENDPOINT})")
        p.add_argument("--timeout", type=float, default=5.0, metavar="S", help="how long to wait for an answer (default 5)")
        p.add_argument("--json", action="store_true", help="print JSON")
        if action == "submit":
            p.add_argument("--task", metavar="KIND", help="the task kind, e.g. crate_to_crate (its tree, and its skill)")
            p.add_argument("--tree", metavar="NAME", help="run this installed or configured tree instead of the kind's")
            p.add_argument("--source", default="", metavar="ID", help="source container (default: where the object is)")
            p.add_argument("--sink", default="", metavar="ID", help="sink container (default: the cell's only other one)")
            p.add_argument("--object", default="", metavar="ID", help="object to move (default: the cell's only one; a loop task, e.g. empty_crate: none or all)")
            p.add_argument("--priority", type=int, default=0, metavar="0-9", help="higher runs first (default 0)")
            p.add_argument("--stack", choices=("never", "when_full", "always"),
                           help="a loop task: set objects on top of those in the sink (two high): never (default), when_full "
                                "(once no floor place is free), always (on top first)")
            p.add_argument("--id", metavar="TASK_ID", help="the task's id (default: a new random one); resubmitting it is safe")
            p.add_argument("--wait", action="store_true", help="follow the task until it ends; exit 0 only on success")
        elif action in ("cancel", "pause", "resume", "status"):
            p.add_argument("task_id", nargs="?" if action != "cancel" else None, default="", metavar="TASK_ID")
        elif action == "watch":
            p.add_argument("task_id", nargs="?", default="", metavar="TASK_ID", help="one task (default: every task)")
            p.add_argument("--tree", action="store_true", help="show the live tree with statuses")
            p.add_argument("--duration", type=float, metavar="S", help="stop after this many seconds (default: Ctrl-C)")
        elif action == "list":
            p.add_argument("--limit", type=int, default=100, metavar="N", help="the newest N tasks (default 100)")


_HELP = {
    "submit": "ask for a task (--task KIND [--source ID --sink ID --object ID] [--wait] [--json])",
    "cancel": "cancel a task (queued: it leaves the queue; running: the robot stops)",
    "pause": "pause the executive: the running task stops at the end of its step",
    "resume": "resume a paused executive",
    "status": "one task's state (or the executive's and every task's)",
    "watch": "follow task states live",
    "list": "every task the executive knows, newest last",
}


def run(args: argparse.Namespace) -> int:
    from handloop.executive.bridge.keys import check_name
    from handloop.executive.bridge.link import open_session
    from handloop.service.client import Supervisor
    from handloop.service.server import DEFAULT_ENDPOINT

    try:
        check_name(args.robot)
    except ValueError as e:
        raise UsageError(f"--robot: {e}") from None
    if not 0 < args.timeout <= 600:
        raise UsageError(f"--timeout must be in (0, 600] s, got {args.timeout:g}")
    if args.task_command == "submit":
        _check_submit(args)
    connect = args.connect or ([] if args.zenoh_config else [DEFAULT_ENDPOINT])
    session = open_session((), connect, args.zenoh_config)
    try:
        sup = Supervisor(session, args.robot, timeout=args.timeout)
        return _COMMANDS[args.task_command](sup, args)
    finally:
        session.close()


def _check_submit(args: argparse.Namespace) -> None:
    if not args.task and not args.tree:
        raise UsageError("submit needs --task KIND (or --tree NAME)")
    if not 0 <= args.priority <= 9:
        raise UsageError(f"--priority must be 0-9, got {args.priority}")
    if args.id is None:
        args.id = uuid.uuid4().hex[:16]


def _submit(sup, args: argparse.Namespace) -> int:
    from handloop.service import messages as m

    try:
        request = m.TaskRequest(version=m.VERSION, task_id=args.id, kind=args.task or "", tree=args.tree or "",
                                source=args.source, sink=args.sink, object=args.object, priority=args.priority)
        if args.stack is not None:
            request.stack = args.stack
        request = m.decode(m.TaskRequest, m.encode(request))  # the executive's own checks, before sending
    except m.MessageError as e:
        raise UsageError(f"--{m.field_of(e) or 'task'}: {e}") from None
    states: queue.Queue = queue.Queue()
    follow = sup.follow(states.put, args.id) if args.wait else None
    try:
        reply = sup.submit(request)
        if not reply.accepted:
            return _print_result(args, {"task_id": args.id, "result": "rejected", "reason": reply.reason,
                                        "field": reply.field, "steps": []}, 1)
        _say(f"task {args.id}: {'already accepted' if reply.duplicate else 'accepted'}, {reply.status}"
             + (f" at position {reply.position}" if reply.position else "")
             + f" ({reply.object}: {reply.source} -> {reply.sink})")
        if not args.wait:
            if args.json:
                print(json.dumps({"task_id": args.id, "accepted": True, "status": reply.status, "position": reply.position,
                                  "duplicate": reply.duplicate, "source": reply.source, "sink": reply.sink, "object": reply.object}))
            return 0
        final, seen = _wait(sup, args.id, states)
    finally:
        if follow is not None:
            follow.undeclare()
    return _print_result(args, _result(final, seen), 0 if final.status == "succeeded" else 1)


def _wait(sup, task_id: str, states: queue.Queue):
    """Every state of the task until a final one (asking for it when none arrives for a while)."""
    from handloop.service import messages as m

    seen: list = []
    newest = None
    while newest is None or newest.status not in m.FINAL:
        try:
            st = states.get(timeout=QUIET_S)
        except queue.Empty:
            found = sup.status(task_id).tasks
            st = found[0] if found else None
            if st is None:
                continue
        if newest is not None and st.seq <= newest.seq:
            continue  # a repeat (or an answer older than a state already seen)
        seen.append(st)
        if newest is None or (st.status, st.step, st.steps_done) != (newest.status, newest.step, newest.steps_done):
            _say(f"task {task_id}: {_line(st)}")
        for o in _newly_settled(newest, st):
            _say(f"task {task_id}: {_settled(o)}")
        newest = st
    return newest, seen


def _objects(st) -> dict:
    """A loop task's objects in state ``st`` by id (none for a single-object task)."""
    from handloop.service.messages import LoopProgress

    return {o.object: o for o in st.loop.objects} if st is not None and isinstance(st.loop, LoopProgress) else {}


def _newly_settled(before, now) -> list:
    """The objects of a loop task that settled (moved, skipped, ...) between two of its states."""
    from handloop.service.messages import SETTLED

    was = _objects(before)
    return [o for o in _objects(now).values() if o.status in SETTLED and (o.object not in was or was[o.object].status not in SETTLED)]


def _settled(o) -> str:
    """One settled object of a loop task as a line."""
    where = f", lies in {o.lies}" if o.status == "dropped" and o.lies else (f", on {o.on}" if isinstance(o.on, str) else "")
    return f"{o.object} {o.status} after {o.attempts} attempt(s){where}" + (f": {o.reason}" if o.reason and o.status != "moved" else "")


def _result(final, seen) -> dict:
    import msgspec

    report = final.report
    result = {"succeeded": "success", "cancelled": "cancelled"}.get(final.status, "failure")
    return {
        "task_id": final.task_id, "result": result, "reason": final.reason, "status": final.status,
        "failed_step": final.failed_step,
        "steps": [{"name": s.name, "status": s.status, "duration_s": s.duration_s, "reason": s.reason} for s in report.steps] if report else [],
        "judged": bool(report and report.judged), "verdict_success": bool(report and report.verdict_success),
        "verdict_reasons": list(report.verdict_reasons) if report else [],
        "duration_s": report.duration_s if report else 0.0,
        "updates": [{"seq": s.seq, "stamp": s.stamp, "status": s.status, "step": s.step, "step_status": s.step_status,
                     "steps_done": s.steps_done, "steps_total": s.steps_total, "position": s.position,
                     **({"current": s.loop.current, "moved": s.loop.moved, "left": s.loop.left} if _objects(s) else {})}
                    for s in seen],
        **({"loop": msgspec.to_builtins(final.loop)} if _objects(final) else {}),
    }


def _print_result(args: argparse.Namespace, result: dict, code: int) -> int:
    if args.json:
        print(json.dumps(result))
    else:
        print(f"task {result['task_id']}: {result['result']}" + (f": {result['reason']}" if result.get("reason") else ""))
        for s in result.get("steps", []):
            print(f"  {s['name']:<12} {s['status']:<8} {s['duration_s']:6.2f} s  {s['reason']}")
    return code


def _act(sup, args: argparse.Namespace) -> int:
    reply = sup.act(args.task_command, args.task_id)
    if args.json:
        print(json.dumps({"action": reply.action, "task_id": reply.task_id, "accepted": reply.accepted, "reason": reply.reason}))
    if not reply.accepted:
        raise CommandError(f"{args.task_command} refused: {reply.reason}")
    if not args.json:
        print(f"{args.task_command}{' ' + args.task_id if args.task_id else ''}: done")
    return 0


def _status(sup, args: argparse.Namespace) -> int:
    found = sup.status(args.task_id)
    if found.reason:
        raise CommandError(found.reason)
    return _print_states(args, found)


def _list(sup, args: argparse.Namespace) -> int:
    if not 1 <= args.limit <= 1000:
        raise UsageError(f"--limit must be 1-1000, got {args.limit}")
    return _print_states(args, sup.status("", args.limit))


def _print_states(args: argparse.Namespace, found) -> int:
    import msgspec

    if args.json:
        print(json.dumps({"executive": msgspec.to_builtins(found.executive), "tasks": msgspec.to_builtins(found.tasks)}))
        return 0
    ex = found.executive
    if ex is not None:
        print(f"executive {ex.executive}: {ex.state}" + (f" ({ex.task_id})" if ex.task_id else "") + f", {ex.queued} queued"
              + (f": {ex.reason}" if ex.reason else ""))
    for st in found.tasks:
        print(f"  {st.task_id:<18} {_line(st)}")
    return 0


def _watch(sup, args: argparse.Namespace) -> int:
    from handloop.service.messages import ExecutiveState

    states: queue.Queue = queue.Queue()
    subs = [sup.follow(states.put, args.task_id), sup.follow_executive(states.put)]
    last: dict[str, tuple] = {}
    t_end = time.monotonic() + args.duration if args.duration is not None else None
    try:
        while t_end is None or time.monotonic() < t_end:
            try:
                st = states.get(timeout=0.2)
            except queue.Empty:
                continue
            if isinstance(st, ExecutiveState):
                key = ("executive", st.state, st.task_id, st.reason)
                if last.get("executive") != key:
                    last["executive"] = key
                    print(f"{time.strftime('%H:%M:%S')} executive {st.state}" + (f" {st.task_id}" if st.task_id else "")
                          + (f": {st.reason}" if st.reason else ""), flush=True)
                continue
            key = (st.status, st.step, st.step_status, st.steps_done, st.position, tuple((o.object, o.status) for o in _objects(st).values()))
            if last.get(st.task_id) == key:
                continue
            last[st.task_id] = key
            print(f"{time.strftime('%H:%M:%S')} {st.task_id} {_line(st)}", flush=True)
            if args.tree and st.live_tree:
                print(st.live_tree, flush=True)
    finally:
        for s in subs:
            s.undeclare()
    return 0


def _line(st) -> str:
    """One task state as a line: status, step, progress, why."""
    parts = [st.status]
    if st.status == "queued" and st.position:
        parts.append(f"position {st.position}")
    if st.step:
        parts.append(f"{st.step} {st.step_status}".strip())
    if st.steps_total:
        parts.append(f"{st.steps_done}/{st.steps_total} steps")
    elif st.steps_done:  # (a loop task repeats its steps: no total)
        parts.append(f"{st.steps_done} steps done")
    if st.failed_step:
        parts.append(f"failed at {st.failed_step}")
    if _objects(st):  # a loop task: its current object and the counts
        loop = st.loop
        parts.append((f"{loop.current}, " if loop.current else "") + f"{loop.moved} moved, {loop.left} left")
    line = ", ".join(parts)
    return line + (f": {st.reason}" if st.reason else "")


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


_COMMANDS = {"submit": _submit, "cancel": _act, "pause": _act, "resume": _act, "status": _status, "watch": _watch, "list": _list}
