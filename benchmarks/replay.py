"""Replay speed: perceive once, assist many (issue 18), every target in one run.

Run: ``.venv/bin/python benchmarks/replay.py [--reps 3] [--quick]``

Every ratio is against the **uncached single-process baseline** measured in the
same run: ``replay_trial(log, out, mode='sa-cbf')`` with the cache off and one
process (perception, decoding, fusion, assistance, MCAP and JSON written,
fsync included). Medians over ``--reps``; wall time (``perf_counter``) next to
the CPU time of this process (``process_time``; perception workers' CPU is not
in it) and the load average, because the machine is shared: rerun when the
load average is above the core count. Not timed: interpreter start-up and one
warm-up replay per block (lazy imports, the rosbags type store, the perception
pool's start) -- except in the CLI block, which times whole ``assistdlo
replay`` processes, start-up included.

Blocks and targets (2-core machine):

1. sample trial, one core (``sched_setaffinity``): a 4-mode sweep
   (``--mode all``) <= 1.6x one SA-CBF replay; a cached SA-CBF replay >= 25x
   real time (stretch 50x; its median over at least ``CACHED_MIN_REPS`` replays);
2. sample trial, both cores: 2 perception workers >= 1.4x faster than 1;
3. CLI, a 40 s ``assistdlo sim record`` trial: cached <= 0.35x the uncached time;
4. a realistic bag made by ``sim record`` (640x480, 15 Hz, two cameras, 30 s;
   generated into a temporary folder, never committed): uncached with 2
   perception workers >= 3x real time, cached >= 20x;
5. per-camera perception at 640x360 <= 10 ms median and the Voronoi trace
   <= 2.5 ms (CPU medians, from ``benchmarks/perception.py``).

``--ab TREE`` is the before/after check of issue 17 instead: the sample trial's
uncached SA-CBF replay, cached SA-CBF replay and 4-mode sweep, timed in
``TREE`` (another checkout with its own ``.venv``, e.g. the code before a
change) and in this checkout alternately, ``--rounds`` times, each in a fresh
process pinned to one core; it prints the medians over the rounds and the
ratio this / TREE (target: at most 1.10, no regression beyond 10 %).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ.setdefault(var, "1")
os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
SAMPLE = ROOT / "data" / "samples" / "sample_trial.bag"
CLI = [sys.executable, "-m", "assistdlo.cli"]
REALISTIC = """[replay]
record_width_px = 640
record_height_px = 480
[perception]
rate_hz = 15.0
"""
ROWS: list[tuple[str, str, str, bool]] = []
# a cached replay of the sample takes about 0.15 s: its median is taken over at least this many
# replays, since on a shared machine a median of 3 follows one burst of other processes
CACHED_MIN_REPS = 15


def load() -> str:
    return f"load {os.getloadavg()[0]:.1f}"


def median_run(fn, reps: int) -> tuple[float, float]:
    """Median (wall s, CPU s of this process) of ``reps`` calls of ``fn``."""
    walls, cpus = [], []
    for _ in range(reps):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return statistics.median(walls), statistics.median(cpus)


def target(name: str, value: float, goal: float, unit: str, higher_is_better: bool) -> None:
    ok = value >= goal if higher_is_better else value <= goal
    sign = ">=" if higher_is_better else "<="
    ROWS.append((name, f"{value:.2f}{unit}", f"{sign} {goal:g}{unit}", ok))


def show(label: str, wall: float, cpu: float, duration: float) -> None:
    print(f"  {label:<44} wall {wall:7.3f} s  cpu {cpu:7.3f} s  {duration / wall:6.1f}x real time "
          f"({duration / cpu:6.1f}x on cpu)  {load()}")


def record(out: Path, seconds: float, params: Path | None = None) -> tuple[Path, float]:
    """``assistdlo sim record`` into ``out`` (seed 0); returns (log, wall s)."""
    cmd = [*CLI, "sim", "record", "--out", str(out), "--duration", str(seconds)]
    if params is not None:
        cmd += ["--params", str(params)]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return out, time.perf_counter() - t0


def children_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def cli_replay(log: Path, out: Path, *flags: str) -> tuple[float, float]:
    """(wall s, CPU s) of one ``assistdlo replay`` process; checks that the cache did what was asked."""
    t0, c0 = time.perf_counter(), children_cpu()
    subprocess.run([*CLI, "replay", str(log), "--mode", "sa-cbf", "--out", str(out), *flags],
                   check=True, capture_output=True, text=True)
    wall, cpu = time.perf_counter() - t0, children_cpu() - c0
    state = json.loads((out / f"{log.stem}.sa-cbf.timing.json").read_text())["perception_cache"]["state"]
    want = {"--no-cache": "off", "--refresh-cache": "refresh"}.get(flags[0] if flags else "", "hit")
    if state != want:
        print(f"  note: a replay asked for {want!r} got cache state {state!r} (the sources changed?)")
    return wall, cpu


def sample_blocks(tmp: Path, reps: int, params) -> None:
    from assistdlo.replay.run import replay_sweep, replay_trial

    cache = tmp / "cache"
    one_core = {sorted(os.sched_getaffinity(0))[0]} if hasattr(os, "sched_setaffinity") else None
    all_cores = set(os.sched_getaffinity(0)) if one_core else None
    if one_core:
        os.sched_setaffinity(0, one_core)
    s = replay_trial(SAMPLE, tmp / "warm", mode="sa-cbf", params=params)  # warm-up
    duration = s["duration_s"]
    replay_trial(SAMPLE, tmp / "fill", mode="sa-cbf", params=params, cache="refresh", cache_folder=cache)
    print(f"1. sample trial {SAMPLE.name} ({duration:.2f} s recorded), one core, {reps} reps")
    base = median_run(lambda: replay_trial(SAMPLE, tmp / "base", mode="sa-cbf", params=params), reps)
    show("uncached sa-cbf, 1 process (baseline)", *base, duration)
    sweep = median_run(lambda: replay_sweep(SAMPLE, tmp / "sweep", modes="all", params=params), reps)
    show("uncached 4-mode sweep (--mode all)", *sweep, duration)
    n_hit = max(reps, CACHED_MIN_REPS)
    hit = median_run(lambda: replay_trial(SAMPLE, tmp / "hit", mode="sa-cbf", params=params, cache="use",
                                          cache_folder=cache), n_hit)
    show(f"cached sa-cbf ({n_hit} reps)", *hit, duration)
    target("sample: 4-mode sweep / one sa-cbf replay (wall)", sweep[0] / base[0], 1.6, "x", False)
    print(f"  (same ratio on cpu: {sweep[1] / base[1]:.2f}x)")
    target("sample: cached sa-cbf, one core (wall)", duration / hit[0], 25, "x rt", True)
    print(f"  (cached on cpu: {duration / hit[1]:.1f}x real time; stretch 50x)")
    if all_cores:
        os.sched_setaffinity(0, all_cores)
    print(f"2. sample trial, {os.cpu_count()} cores: perception workers")
    replay_trial(SAMPLE, tmp / "warm2", mode="sa-cbf", params=params, perception_workers=2)  # pool start
    w1 = median_run(lambda: replay_trial(SAMPLE, tmp / "w1", mode="sa-cbf", params=params), reps)
    show("uncached, 1 perception worker (in process)", *w1, duration)
    w2 = median_run(lambda: replay_trial(SAMPLE, tmp / "w2", mode="sa-cbf", params=params,
                                         perception_workers=2), reps)
    show("uncached, 2 perception workers (warm pool)", *w2, duration)
    target("sample: speed-up of 2 perception workers over 1 (wall)", w1[0] / w2[0], 1.4, "x", True)


def cli_block(tmp: Path, reps: int, seconds: float) -> None:
    log, gen = record(tmp / "cli_trial.bag", seconds)
    env_cache = tmp / "cli_cache"
    os.environ["ASSISTDLO_CACHE"] = str(env_cache)
    print(f"3. CLI on a {seconds:g} s `sim record` trial (generated in {gen:.1f} s), whole processes, "
          f"{reps} reps")
    cli_replay(log, tmp / "cli_fill", "--refresh-cache")
    unc = [cli_replay(log, tmp / "cli_unc", "--no-cache") for _ in range(reps)]
    hit = [cli_replay(log, tmp / "cli_hit") for _ in range(reps)]
    (uw, uc), (hw, hc) = ((statistics.median(w for w, _ in r), statistics.median(c for _, c in r))
                          for r in (unc, hit))
    print(f"  uncached (--no-cache) {uw:.2f} s wall {uc:.2f} s cpu; cached {hw:.2f} s wall {hc:.2f} s cpu; "
          f"start-up included  {load()}")
    target(f"CLI {seconds:g} s trial: cached / uncached (wall)", hw / uw, 0.35, "x", False)
    print(f"  (same ratio on cpu: {hc / uc:.2f}x)")


def realistic_block(tmp: Path, reps: int, seconds: float, params) -> None:
    from assistdlo.replay.run import replay_trial

    cfg = tmp / "realistic.toml"
    cfg.write_text(REALISTIC)
    log, gen = record(tmp / "realistic.bag", seconds, cfg)
    cache = tmp / "real_cache"
    print(f"4. realistic bag: 640x480, 15 Hz, two cameras, {seconds:g} s (`sim record`, "
          f"{log.stat().st_size / 1e6:.0f} MB, generated in {gen:.1f} s), {reps} reps")
    base = median_run(lambda: replay_trial(log, tmp / "r1", mode="sa-cbf", params=params), 1)
    show("uncached, 1 process (baseline, 1 rep)", *base, seconds)
    w2 = median_run(lambda: replay_trial(log, tmp / "r2", mode="sa-cbf", params=params,
                                         perception_workers=2, cache="refresh", cache_folder=cache), reps)
    show("uncached, 2 perception workers (writes cache)", *w2, seconds)
    hit = median_run(lambda: replay_trial(log, tmp / "r3", mode="sa-cbf", params=params, cache="use",
                                          cache_folder=cache), reps)
    show("cached", *hit, seconds)
    target("realistic: uncached, 2 perception workers (wall)", seconds / w2[0], 3, "x rt", True)
    target("realistic: cached (wall)", seconds / hit[0], 20, "x rt", True)


def _replay_functions(tree: Path):
    """``(replay_trial, replay_sweep)`` of a checkout (the module moved from io to replay)."""
    sys.path.insert(0, str(tree))
    try:
        from assistdlo.replay.run import replay_sweep, replay_trial
    except ImportError:  # a checkout from before the replay package
        from assistdlo.io.replay import replay_sweep, replay_trial
    return replay_trial, replay_sweep


def measure_tree(tree: Path, reps: int) -> dict[str, list[float]]:
    """Median (wall s, CPU s) of the sample's uncached, cached and swept replays, in this process."""
    replay_trial, replay_sweep = _replay_functions(tree)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    sample = tree / "data" / "samples" / "sample_trial.bag"
    tmp = Path(tempfile.mkdtemp(prefix="assistdlo_ab_"))
    try:
        cache = tmp / "cache"
        replay_trial(sample, tmp / "warm", mode="sa-cbf")
        replay_trial(sample, tmp / "fill", mode="sa-cbf", cache="refresh", cache_folder=cache)
        runs = {
            "uncached sa-cbf": lambda: replay_trial(sample, tmp / "u", mode="sa-cbf"),
            "cached sa-cbf": lambda: replay_trial(sample, tmp / "c", mode="sa-cbf", cache="use",
                                                  cache_folder=cache),
            "4-mode sweep": lambda: replay_sweep(sample, tmp / "s", modes="pt,va,sa-lb,sa-cbf"),
        }
        return {name: list(median_run(fn, reps)) for name, fn in runs.items()}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def ab_block(base: Path, rounds: int, reps: int) -> None:
    """``base`` against this checkout, alternating fresh processes (see the module docstring)."""
    base = base.resolve()
    trees = {"base": base, "this": ROOT}
    got: dict[str, list[dict[str, list[float]]]] = {"base": [], "this": []}
    print(f"A/B: base {base} ({base / '.venv/bin/python'}) against this {ROOT}, {rounds} rounds x "
          f"{reps} reps, one core, alternating  {load()}")
    for i in range(rounds):
        for tag in (("base", "this") if i % 2 == 0 else ("this", "base")):
            tree = trees[tag]
            py = tree / ".venv" / "bin" / "python"
            out = subprocess.run([str(py if py.exists() else sys.executable), str(Path(__file__).resolve()),
                                  "--measure", str(tree), "--reps", str(reps)], check=True,
                                 capture_output=True, text=True, cwd=tree).stdout
            got[tag].append(json.loads(out.strip().splitlines()[-1]))
            row = "  ".join(f"{k} {v[0]:.3f}/{v[1]:.3f}" for k, v in got[tag][-1].items())
            print(f"  round {i + 1} {tag:<4}  wall/cpu s: {row}  {load()}")
    print(f"  medians over {rounds} rounds (wall s, cpu s) and ratio this / base:")
    for name in got["base"][0]:
        med = {t: [statistics.median(r[name][j] for r in got[t]) for j in (0, 1)] for t in got}
        ratio = [med["this"][j] / med["base"][j] for j in (0, 1)]
        print(f"  {name:<16} base {med['base'][0]:.3f} / {med['base'][1]:.3f}   this {med['this'][0]:.3f} / "
              f"{med['this'][1]:.3f}   ratio wall {ratio[0]:.3f}  cpu {ratio[1]:.3f}")
        target(f"A/B {name}: this / base (cpu)", ratio[1], 1.10, "x", False)


def perception_block(reps: int) -> None:
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import numpy as np
    from perception import bench_resolution

    from assistdlo.params import load_params
    from assistdlo.sim.evaluate import reference_segmenter

    params = load_params()
    segs = {r: reference_segmenter(r, params) for r in ("Blue", "Green", "Red", "Orange")}
    r = bench_resolution(640, 360, params, segs, 12, reps)
    med = {k: float(np.median(np.array(v)[:, 1])) for k, v in r["times"].items()}
    print(f"5. perception at 640x360, 24 frames x {reps} repeats, one thread (CPU medians)  {load()}")
    for k in ("per-camera full", "per-camera instance", "trace (voronoi)", "trace (skeletonize)"):
        print(f"  {k:<24} {med[k]:6.2f} ms")
    target("per-camera perception at 640x360 (cpu median)", med["per-camera full"], 10, " ms", False)
    target("Voronoi trace at 640x360 (cpu median)", med["trace (voronoi)"], 2.5, " ms", False)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="short generated bags (4 s, 6 s), to try the script")
    ap.add_argument("--blocks", default="sample,cli,realistic,perception",
                    help="comma-separated blocks to run (default: all): sample, cli, realistic, perception")
    ap.add_argument("--ab", type=Path, metavar="TREE",
                    help="instead: A/B of the sample's replays against another checkout (its own .venv)")
    ap.add_argument("--rounds", type=int, default=5, help="A/B rounds (default 5)")
    ap.add_argument("--measure", type=Path, metavar="TREE", help=argparse.SUPPRESS)  # one A/B process
    args = ap.parse_args()
    if args.measure is not None:
        print(json.dumps(measure_tree(args.measure.resolve(), args.reps)))
        return
    if args.ab is not None:
        ab_block(args.ab, args.rounds, args.reps)
        print_targets()
        return
    from assistdlo.params import load_params

    params = load_params()
    tmp = Path(tempfile.mkdtemp(prefix="assistdlo_bench_"))
    print(f"replay benchmark: {os.cpu_count()} CPUs, {load()}; baseline = uncached single-process "
          "sa-cbf replay of the same log in this run")
    blocks = {b.strip() for b in args.blocks.split(",")}
    try:
        if "sample" in blocks:
            sample_blocks(tmp, args.reps, params)
        if "cli" in blocks:
            cli_block(tmp, args.reps, 4.0 if args.quick else 40.0)
        if "realistic" in blocks:
            realistic_block(tmp, args.reps, 6.0 if args.quick else 30.0, params)
        if "perception" in blocks:
            perception_block(3 if args.quick else 5)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print_targets()


def print_targets() -> None:
    print(f"\ntargets ({load()}):")
    for name, value, goal, ok in ROWS:
        print(f"  {'PASS' if ok else 'MISS'}  {name:<56} {value:>10}  (target {goal})")


if __name__ == "__main__":
    main()
