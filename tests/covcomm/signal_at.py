"""Run ``covcomm`` and send it a signal at a chosen instant of its own execution.

``python signal_at.py LOG SIGNUM WHEN -- ARGS...`` runs ``covcomm ARGS...`` (as the console
script does) with an audit hook (`sys.addaudithook`) that counts the interpreter's audited
events (``open``, ``import``, ``os.rename``, ``os.remove``, ``subprocess.Popen``, …) and, at
the instant ``WHEN``, sends this process ``SIGNUM`` (`os.kill`; Python's handler runs at the next
instruction, inside the hook, so where the handler raises the audited operation itself does not
happen: the instant is just before it):

- ``N`` (an integer): at the N-th audited event (``id()`` not counted);
- ``EVENT:TEXT:K``: at the K-th event named EVENT whose arguments contain TEXT;
- ``0``: never (a calibration run).

Every event up to the signal is written to LOG as ``index<TAB>event<TAB>arguments`` (then
``sent<TAB>index`` if the signal was sent), so a calibration run lists the instants a test can
choose from. The instants are the program's own:
the same on a loaded machine as on an idle one.
"""

from __future__ import annotations

import os
import sys

#: Events too frequent (``id()``, tens of thousands while drawing) or of this hook itself.
_NOISE = frozenset(("os.kill", "sys.addaudithook", "builtins.id"))


def _trigger(when: str) -> tuple[int, str, str, int]:
    if ":" not in when:
        return int(when), "", "", 0
    event, text, k = when.rsplit(":", 2) if when.count(":") >= 2 else (when, "", "1")
    return 0, event, text, int(k)


def main() -> int:
    log_path, signum, when = sys.argv[1], int(sys.argv[2]), sys.argv[3]
    args = sys.argv[sys.argv.index("--") + 1 :]
    at_index, event_name, text, k = _trigger(when)
    lines: list[str] = []
    state = {"n": 0, "matched": 0, "sent": False}

    def hook(event: str, event_args: tuple) -> None:
        if state["sent"] or event in _NOISE or event.startswith("sys._"):
            return
        state["n"] += 1
        shown = " ".join(repr(a)[:120] for a in event_args[:2]).replace("\t", " ")
        lines.append(f"{state['n']}\t{event}\t{shown}")
        fire = at_index and state["n"] == at_index
        if event_name and event == event_name and text in shown:
            state["matched"] += 1
            fire = state["matched"] == k
        if fire:
            state["sent"] = True
            lines.append(f"sent\t{state['n']}")
            os.kill(os.getpid(), signum)

    sys.addaudithook(hook)
    sys.argv = ["covcomm", *args]
    try:
        from covcomm._entry import main as entry

        return entry()
    finally:
        with open(log_path, "w") as f:
            f.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
