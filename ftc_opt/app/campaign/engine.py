"""Running a campaign: every (scenario, method) episode, serially or on a Ray cluster.

The driver samples the scenarios, skips the episodes whose result file already exists (so a rerun
resumes after Ctrl-C or a lost machine), fills the compile cache once per (robot, method,
anticipated joints) so that workers do not compile the same code concurrently, and dispatches the
rest. Workers return records; the driver writes one file per episode,
``<out>/episodes/<scenario id>.<method>.json``, atomically (temporary file in the same folder,
then rename), stamped with the code's provenance. Workers therefore need no shared file system.

With ``engine="ray"`` Ray starts a local cluster of ``workers`` CPUs, or joins the cluster at
``address`` (``ray start --head`` elsewhere; ftc_opt must be installed on its nodes). Each task is
one episode, retried up to :data:`MAX_RETRIES` times when its worker dies; an episode that still
cannot finish is recorded as a halt with the Ray error, never lost silently. Workers run one BLAS
and OpenMP thread each. At most ``2 x workers`` tasks are in flight, so an interruption loses
little work.

Results do not depend on the engine, the number of workers, the order of execution or
``PYTHONHASHSEED``: each episode's outcome is a function of its scenario and the code alone.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from ... import atomic
from ...campaign.distribution import CampaignError, Scenario, ScenarioDistribution
from ...campaign.sampling import sample_scenarios
from ...machine import machine_description
from ..methods import make_controller, registered_methods
from ..provenance import provenance
from .episode import DETECTION_MODES, campaign_robot, run_campaign_episode

Engine = Literal["serial", "ray"]
ENGINES: tuple[str, ...] = ("serial", "ray")
MAX_RETRIES = 3
THREAD_ENV = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "BLIS_NUM_THREADS": "1",
}
"""Environment of Ray workers: one BLAS / OpenMP thread per worker."""


@dataclass
class CampaignStore:
    """The folder of one campaign: ``campaign.json`` and ``episodes/*.json``."""

    root: Path

    @property
    def episodes(self) -> Path:
        return self.root / "episodes"

    def path(self, scenario_id: str, method: str) -> Path:
        return self.episodes / f"{scenario_id}.{method}.json"

    def done(self, scenario_id: str, method: str) -> bool:
        """True when the episode has a result; an episode whose worker died on every retry
        (a ``crash`` record) is not done: a rerun tries it again."""
        path = self.path(scenario_id, method)
        if not path.is_file():
            return False
        return not json.loads(path.read_text(encoding="utf-8")).get("crash", False)

    def write(self, record: dict[str, Any]) -> Path:
        return atomic.write_json(self.path(record["scenario_id"], record["method"]), record)

    def records(self, only_planned: bool = True) -> list[dict[str, Any]]:
        """The episode records, ordered by (robot, scenario index, method).

        With ``only_planned`` (and a ``campaign.json``), only the episodes of the campaign's
        current plan: files left by an earlier, different distribution in the same folder are
        ignored (:meth:`stale` lists them).
        """
        out = [
            json.loads(p.read_text(encoding="utf-8")) for p in sorted(self.episodes.glob("*.json"))
        ]
        planned = self.planned() if only_planned else None
        if planned is not None:
            out = [r for r in out if (r["scenario_id"], r["method"]) in planned]
        return sorted(out, key=lambda r: (r["robot"], r["index"], r["method"]))

    def planned(self) -> set[tuple[str, str]] | None:
        """The (scenario id, method) pairs of ``campaign.json``, None without one."""
        meta = self.root / "campaign.json"
        if not meta.is_file():
            return None
        data = json.loads(meta.read_text(encoding="utf-8"))
        methods = data["distribution"]["methods"]
        return {(sid, m) for sid in data["scenarios"] for m in methods}

    def stale(self) -> int:
        """Number of episode files not in the current plan."""
        planned = self.planned()
        if planned is None:
            return 0
        return sum(
            (p.name.split(".")[0], p.name.split(".")[1]) not in planned
            for p in self.episodes.glob("*.json")
        )


@dataclass
class CampaignProgress:
    """Counters of a running campaign (for the progress bar and the caller)."""

    total: int
    skipped: int = 0
    finished: int = 0
    survived: int = 0
    crashed: int = 0
    wall_s: float = 0.0
    per_method: dict[str, list[int]] = field(default_factory=dict)

    def add(self, record: dict[str, Any]) -> None:
        self.finished += 1
        ok = bool(record["outcome"]["survived"])
        self.survived += ok
        halt = record["outcome"]["halt"]
        self.crashed += bool(halt and "exception" in halt)
        pm = self.per_method.setdefault(record["method"], [0, 0])
        pm[0] += ok
        pm[1] += 1

    @property
    def episodes_per_minute(self) -> float:
        return 60.0 * self.finished / self.wall_s if self.wall_s > 0 else float("nan")


def plan(dist: ScenarioDistribution) -> list[tuple[Scenario, str]]:
    """Every (scenario, method) pair of the campaign, in a fixed order."""
    valid = registered_methods()
    for m in dist.methods:
        if m not in valid:
            raise CampaignError(f"unknown method {m!r}; valid methods: {', '.join(valid)}")
    robots = {name: campaign_robot(name) for name in dist.robots}
    return [(s, m) for s in sample_scenarios(dist, robots) for m in dist.methods]


def warm_cache(pairs: Iterable[tuple[Scenario, str]], echo: Callable[[str], None]) -> None:
    """Build one controller per (robot, method, anticipated joints) so that every compiled
    function the episodes need is in the compile cache before workers start."""
    seen: set[tuple[str, str, tuple[str, ...]]] = set()
    for sc, method in pairs:
        key = (sc.robot, method, sc.anticipated)
        if key in seen:
            continue
        seen.add(key)
        t0 = time.perf_counter()
        make_controller(campaign_robot(sc.robot), method, list(sc.anticipated))
        dt = time.perf_counter() - t0
        if dt > 2.0:
            echo(f"  compiled {sc.robot}/{method} for {list(sc.anticipated)} in {dt:.1f} s")


def _crash_record(sc: Scenario, method: str, exc: BaseException) -> dict[str, Any]:
    """The record of an episode whose worker died on every attempt."""
    return {
        "scenario_id": sc.id,
        "robot": sc.robot,
        "index": sc.index,
        "method": method,
        "crash": True,
        "outcome": {
            "survived": False,
            "halt": {
                "t": 0.0,
                "cause": "simulator_error",
                "exception": {"type": type(exc).__name__, "message": str(exc)[:500]},
            },
            "halt_phase": "crash",
            "phases": {"pre": None, "failure": None, "post": None},
            "n_ticks": 0,
            "log_sha256": None,
        },
        "timing": {"tick_us": {"median": None, "p99": None, "max": None}, "tick_hist": {}},
        "scenario": sc.to_dict(),
    }


def _episode_task(scenario: dict[str, Any], method: str, detection: str) -> dict[str, Any]:
    """What a worker runs: one episode, plus the worker's machine description."""
    rec = run_campaign_episode(Scenario.from_dict(scenario), method, detection)
    rec["timing"]["machine"] = machine_description()
    return rec


def _run_serial(
    pending: Sequence[tuple[Scenario, str]],
    sink: Callable[[dict[str, Any]], None],
    detection: str,
) -> None:
    for sc, method in pending:
        sink(_episode_task(sc.to_dict(), method, detection))


def _run_ray(
    pending: Sequence[tuple[Scenario, str]],
    sink: Callable[[dict[str, Any]], None],
    workers: int | None,
    address: str | None,
    detection: str,
) -> None:
    import ray

    started = False
    if not ray.is_initialized():
        env = {**THREAD_ENV}
        # the driver's cache, code and OpenBLAS kernels (ftc_opt._blas), if set
        for var in ("FTC_OPT_CACHE", "PYTHONPATH", "OPENBLAS_CORETYPE"):
            if var in os.environ:
                env[var] = os.environ[var]
        ray.init(
            address=address,
            num_cpus=workers if address is None else None,
            include_dashboard=False,
            log_to_driver=False,
            runtime_env={"env_vars": env},
        )
        started = True
    try:
        capacity = workers or int(ray.cluster_resources().get("CPU", 1))
        task = ray.remote(num_cpus=1, max_retries=MAX_RETRIES)(_episode_task)
        queue = list(pending)
        queue.reverse()
        inflight: dict[Any, tuple[Scenario, str]] = {}
        while queue or inflight:
            while queue and len(inflight) < 2 * capacity:
                sc, method = queue.pop()
                inflight[task.remote(sc.to_dict(), method, detection)] = (sc, method)
            ready, _ = ray.wait(list(inflight), num_returns=1)
            for ref in ready:
                sc, method = inflight.pop(ref)
                try:
                    rec = ray.get(ref)
                except Exception as exc:  # the worker died MAX_RETRIES + 1 times
                    rec = _crash_record(sc, method, exc)
                sink(rec)
    finally:
        if started:
            ray.shutdown()


def run_campaign(
    dist: ScenarioDistribution,
    out: Path,
    engine: Engine = "ray",
    workers: int | None = None,
    address: str | None = None,
    progress: bool = True,
    echo: Callable[[str], None] = print,
    detection: str = "oracle",
) -> CampaignProgress:
    """Run every unfinished episode of ``dist`` into the campaign folder ``out``; with
    ``detection="observer"`` the controllers find the failures themselves
    (:func:`~.episode.run_campaign_episode`)."""
    if detection not in DETECTION_MODES:
        raise CampaignError(f"unknown detection {detection!r}; valid: {', '.join(DETECTION_MODES)}")
    if engine not in ENGINES:
        raise CampaignError(f"unknown engine {engine!r}; valid engines: {', '.join(ENGINES)}")
    if workers is not None and workers < 1:
        raise CampaignError(f"workers must be ≥ 1, got {workers}")
    store = CampaignStore(atomic.check_output_dir(out))
    atomic.check_output_dir(store.episodes)
    meta = store.root / "campaign.json"
    if meta.is_file():
        before = json.loads(meta.read_text(encoding="utf-8")).get("detection", "oracle")
        if before != detection:
            raise CampaignError(
                f"{out} holds a campaign run with detection={before!r}, not {detection!r}: "
                "use another folder"
            )
    pairs = plan(dist)
    atomic.write_json(
        store.root / "campaign.json",
        {
            "distribution": dist.to_dict(),
            "detection": detection,
            "episodes": len(pairs),
            "scenarios": [s.id for s in dict.fromkeys(s for s, _ in pairs)],
        },
    )
    pending = [(s, m) for s, m in pairs if not store.done(s.id, m)]
    prog = CampaignProgress(total=len(pairs), skipped=len(pairs) - len(pending))
    echo(
        f"campaign {dist.name}: {len(pairs)} episodes, {prog.skipped} already done, "
        f"{len(pending)} to run ({engine})"
    )
    if not pending:
        return prog
    t_warm = time.perf_counter()
    warm_cache(pending, echo)
    warm_s = time.perf_counter() - t_warm
    prov = provenance()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(pending), unit="ep", file=sys.stderr, desc=dist.name)

    def sink(rec: dict[str, Any]) -> None:
        rec["provenance"] = prov
        store.write(rec)
        prog.add(rec)
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(f"survived {prog.survived}/{prog.finished}")

    t0 = time.perf_counter()
    try:
        if engine == "serial":
            _run_serial(pending, sink, detection)
        else:
            _run_ray(pending, sink, workers, address, detection)
    finally:
        prog.wall_s = time.perf_counter() - t0
        if bar is not None:
            bar.close()
    atomic.write_json(
        store.root / "run.json",
        {
            "engine": engine,
            "detection": detection,
            "workers": workers,
            "address": address,
            "episodes_run": prog.finished,
            "episodes_skipped": prog.skipped,
            "wall_s": prog.wall_s,
            "warm_up_s": warm_s,
            "episodes_per_minute": prog.episodes_per_minute,
            "machine": machine_description(),
            **prov,
        },
    )
    echo(
        f"campaign {dist.name}: {prog.finished} episodes in {prog.wall_s:.0f} s "
        f"({prog.episodes_per_minute:.1f} per minute), {prog.survived} survived, "
        f"{prog.crashed} ended by an exception"
    )
    return prog
