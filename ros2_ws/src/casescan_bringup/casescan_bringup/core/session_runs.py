"""The goal runs of a session (one per ``execute_scan`` goal sent) and what a dead recorder lost.

ROS-free. A session normally has one run; every simulator restart adds one that resumes from
the last completed pose. :meth:`RunLog.rows` is what ``session.json``, the report
(``session_runs``) and the printed summary show.
"""
from __future__ import annotations

import time
from typing import Any, Optional


class RunLog:
    """The runs of one session, in order.

    Each run: ``start_index``, ``pose_index`` (last pose seen in the feedback),
    ``last_completed`` (last completed pose), ``points``, ``frames``, ``outcome``,
    ``started_wall`` / ``ended_wall`` (wall clock, s) and ``recorded_before`` (point clouds the
    recorder had received when the run started).
    """

    def __init__(self) -> None:
        """Start with no run."""
        self.runs: list[dict[str, Any]] = []

    def __len__(self) -> int:
        """Return the number of runs."""
        return len(self.runs)

    @property
    def last(self) -> Optional[dict[str, Any]]:
        """The current (last) run, or None before the first goal."""
        return self.runs[-1] if self.runs else None

    def start(self, start_index: int, recorded_before: int) -> dict[str, Any]:
        """Add a run that starts at pose ``start_index``; return it."""
        run: dict[str, Any] = {'start_index': int(start_index), 'pose_index': int(start_index),
                               'last_completed': int(start_index), 'points': 0,
                               'started_wall': time.time(), 'outcome': 'running',
                               'recorded_before': int(recorded_before)}
        self.runs.append(run)
        return run

    def progress(self, pose_index: int, points: int) -> None:
        """Record feedback of the current run: moving to ``pose_index``, ``points`` so far.

        Moving to pose p means the segment ending at pose p - 1 is complete.
        """
        run = self.last
        if run is None:
            return
        run['pose_index'] = int(pose_index)
        run['last_completed'] = max(int(run['start_index']), int(pose_index) - 1)
        run['points'] = int(points)

    def finished(self, success: bool, message: str, points: int, frames: int,
                 last_completed: int) -> None:
        """Record the result of the current run."""
        run = self.last
        assert run is not None, 'no run started'
        run.update(outcome=('completed: ' if success else 'failed: ') + message,
                   points=int(points), frames=int(frames), last_completed=int(last_completed),
                   ended_wall=time.time())

    def died(self, code: int) -> int:
        """Record that the simulator died during the current run.

        :returns: the pose to resume from (the last completed pose: the interrupted segment
            is run again from its start).
        """
        run = self.last
        assert run is not None, 'no run started'
        run['outcome'] = f'simulator died (exit code {code})'
        run['ended_wall'] = time.time()
        return int(run['last_completed'])

    def rows(self) -> list[dict[str, Any]]:
        """Return the runs with the gaps between them (for the report and the summary).

        :returns: one dict per run: start index, last completed pose, pose index, points,
            frames, outcome, and for a resumed run the gap (wall seconds without a running
            goal, ``gap_s``) and the poses run again (``rerun_poses``: from the resume index
            to the pose the interrupted run had reached).
        """
        rows = []
        for i, run in enumerate(self.runs):
            row = {k: run.get(k) for k in ('start_index', 'last_completed', 'pose_index',
                                           'points', 'frames', 'outcome')}
            if i:
                prev = self.runs[i - 1]
                row['gap_s'] = round(float(run['started_wall'])
                                     - float(prev.get('ended_wall', run['started_wall'])), 3)
                row['rerun_poses'] = [int(run['start_index']), int(prev['pose_index'])]
            rows.append(row)
        return rows


def recorder_loss(exit_code: Optional[int], last_status: dict[str, Any],
                  message_counts: Optional[dict[str, int]], lost_bytes: int,
                  points_topic: str, points_measured: int) -> dict[str, Any]:
    """Say what the bag of a recorder that died lost.

    Compares the recovered bag with the recorder's last ``recorder/status`` (what it had
    received and written by then) and with the simulator's feedback (points measured).

    :param exit_code: the recorder's exit code.
    :param last_status: its last status (``received`` / ``written``: topic -> count).
    :param message_counts: topic -> messages in the recovered bag; None when the bag was
        already readable (no recovery needed).
    :param lost_bytes: bytes of an unfinished chunk dropped by the recovery.
    :param points_topic: the resolved ``points`` topic.
    :param points_measured: points the simulator had measured by the end.
    :returns: the ``recorder_lost`` entry of ``session.json`` and the summary.
    """
    counts = dict(message_counts or {})
    received = {k: int(v) for k, v in (last_status.get('received') or {}).items()}
    return {
        'exit_code': exit_code, 'last_status': dict(last_status),
        'recovered': message_counts is not None, 'messages_in_bag': sum(counts.values()),
        'messages_in_bag_by_topic': counts,
        'received_at_last_status': sum(received.values()),
        'written_at_last_status': sum(int(v) for v in
                                      (last_status.get('written') or {}).values()),
        'clouds_in_bag': int(counts.get(points_topic, 0)),
        'clouds_received_at_last_status': received.get(points_topic, 0),
        'points_measured_by_the_simulator': int(points_measured),
        'truncated_bytes': int(lost_bytes),
    }
