"""Process supervision of a session: start the node processes, watch them, restart, stop.

ROS-free. Every child is a :class:`casescan_common.core.processes.ChildProcess` (own session,
default signal dispositions) with its output in ``<logs>/<label>.log``; the supervisor keeps
them in start order, writes their pids to ``pids.json``, says which one died, restarts one
with the same command line, and stops them in a given order (recorder first by default, so
its bag is closed while the nodes still run).

The session runner passes :func:`casescan_common.core.processes.parent_death_signal` as the
``preexec`` hook (it runs in every child before exec), so a runner that is killed takes its
children with it; it stops them simulator first (the ``order`` argument of
:meth:`Supervisor.stop`).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Callable, Optional, Sequence

from casescan_common.core.processes import ChildProcess


class Child(ChildProcess):
    """A node process of the session, its output in a log file.

    :param label: short name in messages and ``pids.json`` (``recorder``, ``io``, ...).
    :param node_name: its node name, without the namespace.
    :param argv: command line.
    :param env: environment.
    :param log: log file.
    :param preexec: run in the child before exec (see :class:`ChildProcess`).
    """

    def __init__(self, label: str, node_name: str, argv: Sequence[str], env: dict[str, str],
                 log: Path, preexec: Optional[Callable[[], None]] = None) -> None:
        """Start the process."""
        self.label = label
        self.node_name = node_name
        super().__init__(argv, env, log, preexec)


class Supervisor:
    """The node processes of one session.

    :param env: environment of every child.
    :param logs: folder of the log files (created).
    :param pids_file: where the pids are written after every start (``pids.json``).
    :param preexec: run in every child before exec; None for nothing.
    """

    def __init__(self, env: dict[str, str], logs: Path, pids_file: Path,
                 preexec: Optional[Callable[[], None]] = None) -> None:
        """Prepare (nothing is started)."""
        self.env = dict(env)
        self.logs = Path(logs)
        self.pids_file = Path(pids_file)
        self.preexec = preexec
        self.children: list[Child] = []

    def start(self, label: str, node_name: str, argv: Sequence[str]) -> Child:
        """Start one child (log ``<logs>/<label>.log``) and record its pid.

        :raises ValueError: when ``label`` is taken.
        """
        if any(c.label == label for c in self.children):
            raise ValueError(f'a child labelled {label!r} is already supervised')
        self.logs.mkdir(parents=True, exist_ok=True)
        child = Child(label, node_name, argv, self.env, self.logs / f'{label}.log',
                      self.preexec)
        self.children.append(child)
        self.write_pids()
        return child

    def child(self, label: str) -> Child:
        """Return the child labelled ``label``.

        :raises KeyError: when there is none.
        """
        for child in self.children:
            if child.label == label:
                return child
        raise KeyError(label)

    def restart(self, label: str, log_name: str, stop_timeout: float = 1.0) -> Child:
        """Stop a child (if it still runs) and start it again with the same command line.

        :param log_name: file name of the new log (the old one is kept).
        :param stop_timeout: s to wait for the old process after SIGTERM.
        :returns: the new child (same place in the start order).
        """
        index = next(i for i, c in enumerate(self.children) if c.label == label)
        old = self.children[index]
        old.stop(timeout=stop_timeout)
        new = Child(label, old.node_name, old.argv, self.env, self.logs / log_name,
                    self.preexec)
        self.children[index] = new
        self.write_pids()
        return new

    def dead(self) -> Optional[Child]:
        """Return the first child (in start order) that is no longer running, or None."""
        return next((c for c in self.children if not c.running()), None)

    def stop(self, timeout: float, order: Optional[Sequence[str]] = None) -> dict[str, int]:
        """Stop every child (SIGTERM, ``timeout`` s, SIGKILL); return label -> exit code.

        :param order: labels in the order to stop them (labels of no child are skipped);
            children not named follow in start order. Default: start order.
        """
        first = [c for label in (order or ()) for c in self.children if c.label == label]
        rest = [c for c in self.children if c not in first]
        return {c.label: c.stop(timeout=timeout) for c in first + rest}

    def write_pids(self) -> None:
        """Write label -> pid of every child to :attr:`pids_file`."""
        self.pids_file.parent.mkdir(parents=True, exist_ok=True)
        self.pids_file.write_text(json.dumps({c.label: c.pid for c in self.children}))
