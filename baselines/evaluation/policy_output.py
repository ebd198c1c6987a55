"""What ``nlink-eval policies`` writes: ``policies.csv`` row by row, and ``policies.md``.

:class:`RowStream` runs each policy's episodes (a block) and appends each row to
``policies.csv`` as its episode ends, whole (:meth:`Table.appender
<baselines.evaluation.table.Table.appender>`: a full disk cuts the file back to its last whole
row), counts it on the progress (:class:`~baselines.evaluation.progress.Progress`: a bar on a
terminal, else a line per tenth of the episodes and one per block) and into its policy's
:class:`~baselines.evaluation.episodes.Tally`; no row is kept in memory, so an interrupted run
keeps every finished episode on disk and a long one needs no more memory than a short one.
:func:`policies_markdown` formats ``policies.md`` from the tallies' summaries.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from baselines.evaluation.episodes import EPISODES, Tally, episode_row
from baselines.evaluation.paired import NOTE, PAIRED_HEADERS, paired_cells
from baselines.evaluation.progress import Progress
from chain_env.constants import DEFAULT_ERROR_LIMIT

__all__ = ["RowStream", "policies_markdown"]


class RowStream:
    """The episodes' rows on their way to ``policies.csv`` (its header written already).

    Args:
        path: ``policies.csv``.
        blocks: The policies to run (one block of episodes each).
        episodes: Episodes per policy.
        progress: Show progress on stderr.

    Attributes:
        tallies: Each policy's :class:`~baselines.evaluation.episodes.Tally`, in run order.
        first_cycles: Each policy's cycles of episode 0 (the GIFs' lengths).
        written: Rows appended so far.
    """

    def __init__(self, path: Path, blocks: int, episodes: int, progress: bool) -> None:
        self.appender = EPISODES.appender(path)
        self.blocks = blocks
        # A line per tenth of the episodes off a terminal too: a long run is never silent.
        self.shown = Progress(
            "nlink-eval policies",
            blocks * episodes,
            unit="episode",
            enabled=progress,
            bar_events=False,
        )
        self.tallies: dict[str, Tally] = {}
        self.first_cycles: dict[str, int] = {}
        self.written = 0

    def run(self, name: str, runner: Callable[..., Any], *args: Any) -> None:
        """Run one policy's episodes (a block) as ``runner(*args, name=name, sink=...)``.

        ``runner`` is :func:`~baselines.evaluation.episodes.run_episodes` or
        :func:`~baselines.evaluation.episodes.run_episodes_lockstep`, ``args`` its positional
        arguments (policy, env settings, episodes, seed, cap).
        """
        tally = self.tallies[name] = Tally()

        def sink(row: dict[str, Any]) -> None:
            self.appender.write(episode_row(row))
            self.written += 1
            tally.add(row)
            if row["episode"] == 0:
                self.first_cycles[name] = int(row["cycles"])
            self.shown.update()

        start = time.perf_counter()
        runner(*args, name=name, sink=sink)
        done = tally.summary()
        self.shown.event(
            f"[{len(self.tallies)}/{self.blocks}] {name}: {done['successes']} / {done['episodes']} "
            f"episodes reached in {time.perf_counter() - start:.1f} s"
        )
        self.shown.postfix(f"{name} done", refresh=False)

    def __enter__(self) -> RowStream:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.shown.close()
        self.appender.close()


def policies_markdown(summaries: Sequence[Mapping[str, Any]], settings: Mapping[str, Any]) -> str:
    """``policies.md``: the ``settings`` line (the split among them) and the summaries' table.

    ``summaries`` hold :data:`~baselines.evaluation.paired.PAIRED_COLUMNS` too.
    """
    from baselines.evaluation.report import format_count, format_sig, markdown_table

    lines = [
        "# NLinkChain: policies on seeded episodes",
        "",
        ", ".join(f"{k} = {v}" for k, v in settings.items()),
        "",
        f"Success = error under {DEFAULT_ERROR_LIMIT:g} within the cap. Cycles are env steps "
        "(one joint moved in cyclic mode; every joint may move in joints mode); their median "
        "and 90th percentile are over the successful episodes only. Joint updates and final "
        "error are medians over all episodes. " + NOTE,
        "",
    ]
    body = [
        [
            str(row["policy"]),
            f"{row['successes']} / {row['episodes']} "
            f"({100.0 * row['successes'] / row['episodes']:.0f} %)",
            format_count(row["cycles_median"]),
            format_sig(row["cycles_p90"]),
            format_count(row["joint_updates_median"]),
            f"{row['final_error_median']:.4g}",
            *paired_cells(row),
        ]
        for row in summaries
    ]
    lines += markdown_table(
        [
            "policy",
            "success",
            "median cycles (successes)",
            "p90 cycles (successes)",
            "median joint updates",
            "median final error",
            *PAIRED_HEADERS,
        ],
        body,
    )
    return "\n".join(lines) + "\n"
