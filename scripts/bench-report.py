#!/usr/bin/env python3
"""Write BENCHMARKS.md's tables from the benchmarks' own output.

Each area of BENCHMARKS.md is the text between `<!-- table:AREA -->` and `<!-- /table:AREA -->`;
this script replaces it with the current table and a line naming the commit, the date, the CPU
and the toolchain it was measured with, and the command. Areas:

  core     criterion's `cargo bench --bench core` estimates (target/criterion)
  router   criterion's `cargo bench --bench service` estimates
  service  the JSON lines of scripts/bench-service.sh (bulk, stream, memory, small)
  cli      the JSON line of scripts/bench-report.sh's command-line run
  targets  the JSON lines of `loadgen targets` and `loadgen targets-job` (bench-report.sh)

Usage: bench-report.py --areas core,router,service,cli,targets [--service FILE] [--cli FILE]
       [--targets FILE]
       [--criterion DIR] [--file BENCHMARKS.md]
       bench-report.py --stamp AREA   (at the start of AREA's run: what it runs on)
An area whose input is missing is left as it is.
"""

import argparse
import datetime
import json
import os
import re
import subprocess
import sys

SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def sci(x, digits=2):
    """x as m×10ⁿ (digits significant figures), plain from 0.01 to 9999."""
    if x == 0 or x != x:
        return str(x)
    e = int(f"{x:e}".split("e")[1])
    if -2 <= e <= 3:
        return f"{x:.{max(digits - 1 - e, 0)}f}"
    m = f"{x / 10**e:.{digits - 1}f}"
    return f"{m}×10{str(e).translate(SUPERSCRIPT)}"


def duration(ns):
    for unit, scale in (("s", 1e9), ("ms", 1e6), ("µs", 1e3)):
        if ns >= scale:
            return f"{ns / scale:.3g} {unit}"
    return f"{ns:.3g} ns"


def sh(*cmd):
    try:
        return subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


# What is measured: a change outside these paths does not change a figure.
CODE = ["src", "benches", "examples", "proto", "build.rs", "Cargo.toml", "Cargo.lock"]


def stamp():
    """The commit, date, CPU and toolchain now: taken when an area is measured."""
    commit = sh("git", "rev-parse", "--short", "HEAD")
    dirty = sh("git", "status", "--porcelain", "--", *CODE)
    if dirty and dirty != "unknown":
        commit += " with uncommitted changes to the code"
    cpu = "unknown"
    for line in sh("lscpu").splitlines():
        if line.startswith("Model name:"):
            cpu = line.split(":", 1)[1].strip()
    return {"commit": commit, "date": datetime.date.today().isoformat(), "cpu": cpu,
            "cpus": os.cpu_count(), "rustc": sh("rustc", "--version").split(" (")[0]}


STAMPS = "target/bench-report"


def provenance(area, command):
    try:
        s = json.load(open(os.path.join(STAMPS, f"{area}.stamp.json")))
    except OSError:
        s = stamp()
    return (f"Measured {s['date']} on commit `{s['commit']}`; CPU: {s['cpu']}, {s['cpus']} vCPUs; "
            f"{s['rustc']}. Command: `{command}`.")


def criterion_median(root, bench_id):
    """Median (ns) and element count of one criterion benchmark, or None."""
    path = os.path.join(root, bench_id, "new")
    try:
        est = json.load(open(os.path.join(path, "estimates.json")))
        bench = json.load(open(os.path.join(path, "benchmark.json")))
    except OSError:
        return None
    elements = (bench.get("throughput") or {}).get("Elements")
    return est["median"]["point_estimate"], elements


# (criterion id, what it measures, target)
CORE = [
    ("dipole_field/magtensor_batch", "dipole field (Eq 1), 4096 points", "≥ 1.2×10⁸ /s"),
    ("dipole_field/magba_dipole_B_batch", "peer: magba `dipole_B_batch`, the same points", "—"),
    ("euler/from_readings_with_moment", "Euler from readings, with moment, 4096 samples", "≥ 3×10⁷ /s"),
    ("euler/corrected_with_moment", "Euler with the first-order offset correction", "—"),
    ("euler/corrected_with_moment_and_plain_covariance",
     "the same with each estimate's covariance by the plain 6×12 Jacobian", "—"),
    ("euler/localize_euler_corrected_world",
     "Euler as the service did it one sample at a time (finiteness, rotation, world estimate)", "—"),
    ("euler/lanes_corrected_world_residual",
     "Euler in vector lanes, four stations a call (the localize job's path, with the residual)", "—"),
    ("euler/lanes_corrected_world_residual_covariance",
     "the lanes with each estimate's covariance (σ given)", "≤ 2× the lanes"),
    ("euler/lanes_response", "the lanes with a sensor response undone (level stations)", "≥ 2×10⁷ /s"),
    ("euler/lanes_tilted_response", "the same, every station tilted (roll 8°, pitch −5°)", "—"),
    ("calibration_12_headings/exact", "exact Δh calibration, 12 headings, known source", "≤ 50 µs"),
    ("calibration_12_headings/linearized", "linearized Δh calibration, 12 headings", "—"),
    ("calibration_12_headings/blind", "blind calibration, 12 headings (7 parameters)", "≤ 500 µs"),
    ("instrument_calibration/array_known_field_24", "array calibration, field known, 24 attitudes", "≤ 1 ms"),
    ("instrument_calibration/array_magnitude_60",
     "array calibration, magnitude only, 60 attitudes (165 unknowns)", "—"),
    ("instrument_calibration/offsets_12", "offsets of all four sensors, 12 tilted attitudes", "≤ 1 ms"),
    ("inversion/nonlinear_per_sample", "nonlinear per-sample fit (Euler start + LM, 6 parameters)", "—"),
    ("inversion/joint_100_stations", "joint fit, 100-station line, 6 parameters", "—"),
    ("inversion/joint_100_stations_with_background", "joint fit with the background (9 parameters)", "—"),
    ("window/euler_window_linear_10", "tensor Euler with base level and drift, windows of 10 samples", "≥ 5×10⁶ /s"),
    ("window/euler_window_linear_30", "the same, windows of 30 samples", "≥ 5×10⁶ /s"),
    ("window/euler_window_linear_100", "the same, windows of 100 samples", "≥ 5×10⁶ /s"),
    ("window/window_fit_30_linear",
     "`window`'s fit of one 30-sample window with drift (12 parameters), σ alone", "≥ 10⁴ /s"),
    ("window/window_fit_30_linear_full_noise",
     "the same under the whole noise model (each sample's Σ whitened)", "≥ 10⁴ /s"),
    ("euler_noise/job_sigma", "the localize job's Euler, 4096 samples, Earth's field known, σ alone", "—"),
    ("euler_noise/job_full_noise_model",
     "the same under the whole noise model (common-mode and attitude terms)", "≤ 2× σ alone"),
    ("detection/amplitude_and_peaks_65536",
     "detection for the target list: the tensor's amplitude over its floor and the peaks along a line, 65,536 samples",
     "≥ 10⁷ /s"),
]

ROUTER = [
    ("service_in_process/healthz", "`GET /healthz`"),
    ("service_in_process/localize_one_sample_euler", "one-sample Euler `localize`, JSON"),
    ("service_in_process/localize_one_sample_euler_body_late", "the same, the body arriving late"),
    ("service_in_process/localize_no_samples_422", "a localize body refused (422, no job)"),
    ("localize_one_sample_parts/decode_json", "of the one-sample job: decoding the JSON body"),
    ("localize_one_sample_parts/run_json_answer", "of the one-sample job: running it and writing its answer"),
]


def core_table(root, command):
    rows = ["| benchmark | median | rate | target |", "|---|---|---|---|"]
    found = 0
    for bench_id, what, target in CORE:
        m = criterion_median(root, bench_id)
        if m is None:
            continue
        found += 1
        ns, elements = m
        rate = f"{sci(elements / ns * 1e9)} /s" if elements else "—"
        rows.append(f"| {what} (`{bench_id}`) | {duration(ns)} | {rate} | {target} |")
    return found and "\n".join([provenance("core", command), ""] + rows)


def router_table(root, command):
    rows = ["| request | median |", "|---|---|"]
    found = 0
    for bench_id, what in ROUTER:
        m = criterion_median(root, bench_id)
        if m is None:
            continue
        found += 1
        rows.append(f"| {what} (`{bench_id}`) | {duration(m[0])} |")
    return found and "\n".join([provenance("router", command), ""] + rows)


def service_table(lines, command):
    by = {}
    for line in lines:
        try:
            o = json.loads(line)
        except ValueError:
            continue
        if o.get("mode") == "stream":
            by[("stream", o["form"])] = o
        elif "mode" in o:
            by[o["mode"]] = o
    if not by:
        return None
    rows = ["| figure | measured | target |", "|---|---|---|"]
    b = by.get("bulk")
    if b:
        msps = lambda k: f"{b[k] / 1e6:.2f}×10⁶ samples/s"
        rows += [
            f"| bulk JSON end to end, 100,000 samples | {msps('json_end_to_end_samples_per_s')}: "
            f"**{b['json_over_parse_only']:.2f}** of serde_json's parse-only rate "
            f"({msps('parse_only_samples_per_s')}) | ≥ 0.5 |",
            f"| bulk protobuf over REST, `sample_columns` | {msps('protobuf_rest_columns_samples_per_s')}: "
            f"**{b['protobuf_columns_over_json']:.1f}×** JSON | ≥ 5× |",
            f"| bulk gRPC, columns | {msps('grpc_columns_samples_per_s')}: "
            f"**{b['grpc_columns_over_json']:.1f}×** JSON | ≥ 5× |",
            f"| bulk protobuf over REST, messages | {msps('protobuf_rest_samples_per_s')}: "
            f"{b['protobuf_over_json']:.2f}× JSON | — |",
            f"| bulk gRPC, messages | {msps('grpc_samples_per_s')}: {b['grpc_over_json']:.2f}× JSON | — |",
        ]
    for form, target in (("columns", "≥ 1×10⁶ samples/s"), ("rows", "—")):
        s = by.get(("stream", form))
        if s:
            rows.append(f"| `LocalizeStream`, one connection, batches of {s['batch']:,} as {form} | "
                        f"**{s['samples_per_s'] / 1e6:.2f}×10⁶ samples/s** | {target} |")
    m = by.get("memory")
    if m:
        rows.append(f"| peak RSS serving the JSON job / the JSON body | {m['peak_rss_bytes'] / 1e6:.1f} MB / "
                    f"{m['json_body_bytes'] / 1e6:.1f} MB = **{m['peak_over_body']:.2f}×** | ≤ 3× |")
    s = by.get("small")
    if s:
        if "localize" in s and isinstance(s["localize"], dict):
            rows.append(f"| one-sample Euler `localize` / `GET /healthz`, {s['connections']} connections (oha) | "
                        f"{s['localize']['rps_median']:,.0f} / {s['healthz']['rps_median']:,.0f} rps: "
                        f"**{s['ratio_median']:.3f}** | ≥ 0.8 |")
        else:
            rs = s["rates_rps"]
            med = lambda k: sorted(r[k] for r in rs)[len(rs) // 2]
            rows.append(f"| one-sample Euler `localize` / `GET /healthz`, {s['concurrency']} connections "
                        f"(`loadgen small`) | {med('localize'):,.0f} / {med('healthz'):,.0f} rps: "
                        f"**{s['localize_over_healthz']:.3f}** (rounds {min(s['rounds']):.3f}–"
                        f"{max(s['rounds']):.3f}) | ≥ 0.8 |")
    return "\n".join([provenance("service", command), ""] + rows)


def cli_table(lines, command):
    for line in lines:
        o = json.loads(line)
        if o.get("mode") == "cli":
            return "\n".join([provenance("cli", command), "",
                              "| run | time | peak RSS |", "|---|---|---|",
                              f"| `magtensor localize` on {o['rows']:,} CSV rows ({o['bytes'] / 1e6:.0f} MB), Euler, "
                              f"CSV out | **{o['seconds']:.2f} s** ({o['rows'] / o['seconds'] / 1e6:.2f}×10⁶ rows/s) | "
                              f"{o['peak_rss_kb'] / 1e3:.0f} MB |"])
    return None


def targets_table(lines, command):
    """The whole targets job: over REST (protobuf columns) and in the process, by survey."""
    runs = {}
    for line in lines:
        o = json.loads(line)
        if o.get("mode") in ("targets", "targets-job"):
            runs[(o["mode"], o["samples"])] = o
    if not runs:
        return None
    sizes = sorted({n for _, n in runs})
    rows = ["| survey (samples) | body | over REST, protobuf columns | in the process | targets found "
            "| median σ of x, y, z |", "|---|---|---|---|---|---|"]
    for n in sizes:
        rest, job = runs.get(("targets", n)), runs.get(("targets-job", n))
        o = rest or job
        std = ", ".join(f"{x * 1e3:.2f}" for x in o["position_std_median_m"])
        cell = lambda r: (f"**{r['seconds_median']:.2f} s** (min {r['seconds_min']:.2f})" if r else "—")
        rows.append(f"| {sci(n)} | {o['body_bytes'] / 1e6:.0f} MB | {cell(rest)} | {cell(job)} | "
                    f"{o['targets_found']} | {std} mm |")
    reps = max(o["reps"] for o in runs.values())
    return "\n".join([provenance("targets", command), "", f"Median (and fastest) of {reps} jobs.", ""] + rows)


def replace(text, area, table):
    pattern = re.compile(rf"(<!-- table:{area} -->\n)(?:.*?\n)?(<!-- /table:{area} -->)", re.S)
    if not pattern.search(text):
        sys.exit(f"BENCHMARKS.md has no <!-- table:{area} --> … <!-- /table:{area} --> section")
    return pattern.sub(lambda m: m.group(1) + table + "\n" + m.group(2), text)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--areas", default="core,router,service,cli")
    p.add_argument("--criterion", default="target/criterion")
    p.add_argument("--service")
    p.add_argument("--cli")
    p.add_argument("--targets")
    p.add_argument("--file", default="BENCHMARKS.md")
    p.add_argument("--stamp", metavar="AREA", help="record the commit, date and CPU of AREA's run")
    a = p.parse_args()
    if a.stamp:
        os.makedirs(STAMPS, exist_ok=True)
        json.dump(stamp(), open(os.path.join(STAMPS, f"{a.stamp}.stamp.json"), "w"))
        return
    text = open(a.file).read()
    commands = {
        "core": "bash scripts/bench-report.sh core",
        "router": "bash scripts/bench-report.sh router",
        "service": "bash scripts/bench-report.sh service",
        "cli": "bash scripts/bench-report.sh cli",
        "targets": "bash scripts/bench-report.sh targets",
    }
    for area in a.areas.split(","):
        if area == "core":
            table = core_table(a.criterion, commands[area])
        elif area == "router":
            table = router_table(a.criterion, commands[area])
        elif area == "service":
            table = a.service and service_table(open(a.service).read().splitlines(), commands[area])
        elif area == "cli":
            table = a.cli and cli_table(open(a.cli).read().splitlines(), commands[area])
        elif area == "targets":
            table = a.targets and targets_table(open(a.targets).read().splitlines(), commands[area])
        else:
            sys.exit(f"unknown area {area!r}: core, router, service, cli, targets")
        if table:
            text = replace(text, area, table)
            print(f"bench-report: wrote the {area} table", file=sys.stderr)
        else:
            print(f"bench-report: no {area} figures to write; left as it is", file=sys.stderr)
    open(a.file, "w").write(text)


if __name__ == "__main__":
    main()
