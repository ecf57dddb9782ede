"""Campaign efficiency: the same paper-case missions serially in-process and on a 2-worker LocalCluster.

One campaign of ``--runs`` missions (paper cases 1 and 2 alternately, seeds from the campaign's
SeedSequence, full duration) is expanded and validated once, then flown

* serially in this process (``workers=0``, single-threaded BLAS), timed as T_serial;
* on a Dask ``LocalCluster`` of ``--workers`` single-threaded worker processes, each with its
  mission process started beforehand (the imports, paid once per worker, are not the
  campaign's cost), timed as T_parallel; the cluster's start-up is printed separately.

Both timings cover ``run_campaign`` whole: dispatch, runs, result collection, tables. The two
``campaign.csv`` must be byte-identical. Prints both times and, on its last line,
``campaign efficiency E`` with E = T_serial / (workers * T_parallel) (target E >= 0.90 with 2
workers on 2 cores).

On a machine shared with other work the wall-clock E means little (two processes get two
shares of an oversubscribed CPU, so E can exceed 1), so the CPU seconds are printed too: the
serial process's against the Dask workers' and their mission processes' (from /proc), whose
ratio is the campaign machinery's overhead whatever the load.

    python benchmarks/campaign.py [--runs 24] [--workers 2]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np
from distributed import Client, wait

from flightsim.resources import data_root
from flightsim.study import campaign_worker as cw
from flightsim.study.campaign import _local_cluster, load_campaign, run_campaign


def cpu_s() -> tuple[float, float]:
    """CPU seconds of this Dask worker and of its mission processes (run on each worker)."""
    tick = os.sysconf("SC_CLK_TCK")
    missions = 0.0
    for p in list(cw._idle):
        fields = Path(f"/proc/{p.proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
        missions += (int(fields[11]) + int(fields[12])) / tick  # utime, stime
    return time.process_time(), missions


def _cluster_cpu(client) -> np.ndarray:
    """(Dask workers, mission processes, this process with the scheduler and the client) CPU seconds."""
    per = np.array(list(client.run(cpu_s).values()))
    return np.array([per[:, 0].sum(), per[:, 1].sum(), time.process_time()])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=24, help="missions (even: half of each paper case)")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    sc = data_root() / "scenarios"
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / "bench.toml"
        f.write_text(f'name = "bench"\nseed = 24\nreplicates = {args.runs // 2}\n'
                     f'scenarios = ["{sc / "paper-case-1.toml"}", "{sc / "paper-case-2.toml"}"]\n')
        c = load_campaign(f)
        cw.warm_up()  # the serial process warm too, as the mission processes are when they report ready
        t0, c0 = time.perf_counter(), time.process_time()
        serial = run_campaign(c, Path(tmp) / "serial", workers=0, progress=False)
        t_serial, cpu_serial = time.perf_counter() - t0, time.process_time() - c0
        t0 = time.perf_counter()
        cluster = _local_cluster(args.workers)
        with Client(cluster) as client:
            workers = list(client.scheduler_info()["workers"])
            wait([client.submit(cw.warm, workers=[w], pure=False, key=f"warm-{i}") for i, w in enumerate(workers)])
            t_start = time.perf_counter() - t0
            c0 = _cluster_cpu(client)
            t0 = time.perf_counter()
            par = run_campaign(c, Path(tmp) / "parallel", client=client, progress=False)
            t_par = time.perf_counter() - t0
            cpu_parts = _cluster_cpu(client) - c0
            cpu_par = cpu_parts.sum()
        cluster.close()
        same = (Path(tmp) / "serial" / "campaign.csv").read_bytes() == (Path(tmp) / "parallel" / "campaign.csv"
                                                                          ).read_bytes()
    load = os.getloadavg()
    print(f"{len(c.runs)} missions: {serial.completed} completed serially, {par.completed} on the cluster; "
          f"failed {serial.failed} / {par.failed}; campaign.csv identical: {'yes' if same else 'NO'}")
    print(f"serial in-process            {t_serial:8.1f} s  ({t_serial / len(c.runs):.2f} s per mission)")
    print(f"LocalCluster({args.workers}) start + warm  {t_start:8.1f} s  (not counted)")
    print(f"LocalCluster({args.workers}) campaign      {t_par:8.1f} s")
    print(f"CPU seconds: serial {cpu_serial:.1f}; cluster {cpu_par:.1f} = mission processes {cpu_parts[1]:.1f} + "
          f"Dask workers {cpu_parts[0]:.1f} + scheduler and client {cpu_parts[2]:.1f}; "
          f"serial / cluster {cpu_serial / cpu_par:.2f}")
    print(f"load average at the end: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} cores")
    print(f"campaign efficiency {t_serial / (args.workers * t_par):.2f}")


if __name__ == "__main__":
    main()
