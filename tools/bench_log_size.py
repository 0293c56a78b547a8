"""How big the daemon's log grows, per channel, and what the logger's drain costs (issue 14 §3).

``python tools/bench_log_size.py --run [--duration 60] [--repeat 1] [--encodings cdr json]``
runs ``kpid run --demo winch`` once per encoding and repeat (interleaved: cdr, json, cdr, json…),
each with ``[logging] high_rate`` set, then reports every log;
``python tools/bench_log_size.py LOG.mcap …`` reports logs that exist.

Per log: the file's MB per minute of log time, each channel's message rate and its share of the
file (its payloads zstd-compressed in 1 MB blocks, as the writer's chunks are: an estimate of what
it costs inside the file), the logger's drain CPU per second of run (``/log_stats`` ``drain_cpu_s``,
logs written since it exists) and what was dropped (rings, writer). On a busy machine the 500 Hz
loops run slower than 500 Hz: the rates are printed, and ``MB/min @500 Hz`` scales each 500 Hz
channel to its nominal rate so runs on machines of different load compare.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

HIGH_RATE = ("/lowstate", "/lowcmd", "/reference/left", "/reference/right")
ROOT = Path(__file__).resolve().parent.parent


def analyse(path: Path) -> dict:
    import zstandard
    from mcap.reader import make_reader

    data: dict[str, list[bytes]] = collections.defaultdict(list)
    enc: dict[str, str] = {}
    t0 = t1 = None
    with open(path, "rb") as f:
        for _schema, ch, m in make_reader(f).iter_messages(log_time_order=False):
            data[ch.topic].append(m.data)
            enc[ch.topic] = ch.message_encoding
            t0 = m.log_time if t0 is None else min(t0, m.log_time)
            t1 = m.log_time if t1 is None else max(t1, m.log_time)
    from kpid.log import read_log

    stats = [r for t, _, r in read_log(path, ["/log_stats"])]
    dur = max((t1 - t0) * 1e-9, 1e-9) if t0 is not None else 1e-9
    z = zstandard.ZstdCompressor(level=3)
    chans = {}
    scaled = 0.0
    for topic, msgs in data.items():
        blob = b"".join(msgs)
        comp = sum(len(z.compress(blob[i:i + (1 << 20)])) for i in range(0, len(blob), 1 << 20))
        rate = len(msgs) / dur
        mb_min = comp / 1e6 / dur * 60
        chans[topic] = {"encoding": enc[topic], "rate_hz": round(rate, 1), "avg_bytes": round(len(blob) / len(msgs)),
                        "mb_per_min": round(mb_min, 2)}
        scaled += mb_min * (500.0 / rate if topic in HIGH_RATE and rate > 0 else 1.0)
    last = stats[-1] if stats else {}
    file_mb_min = path.stat().st_size / 1e6 / dur * 60
    est = sum(c["mb_per_min"] for c in chans.values())
    return {
        "file": str(path), "duration_s": round(dur, 1), "file_mb_per_min": round(file_mb_min, 2),
        # the file at every 500 Hz channel's nominal rate: the channels' estimate, scaled, times file/estimate
        "file_mb_per_min_at_500hz": round(scaled * file_mb_min / est, 2) if est else None,
        "drain_cpu_s_per_s": round(last["drain_cpu_s"] / dur, 4) if "drain_cpu_s" in last else None,
        "ring_dropped": sum((last.get("ring_dropped") or {}).values()) if last else None,
        "channels": dict(sorted(chans.items(), key=lambda kv: -kv[1]["mb_per_min"])),
    }


def run(encoding: str, duration: float, out: Path) -> Path:
    cfg_src = (ROOT / "configs" / "sim.toml").read_text()
    if "high_rate" in cfg_src:
        lines = [f'high_rate = "{encoding}"' if ln.split("=")[0].strip() == "high_rate" else ln
                 for ln in cfg_src.splitlines()]
        cfg_text = "\n".join(lines) + "\n"
    else:
        cfg_text = cfg_src.replace("[logging]\n", f'[logging]\nhigh_rate = "{encoding}"\n', 1)
    cfg = out / f"sim-{encoding}.toml"
    zc = out / "zenoh.json5"  # an ephemeral port: nothing needs to reach this daemon, nothing else collides with it
    zc.write_text((ROOT / "configs" / "zenoh.json5").read_text().replace("tcp/127.0.0.1:7447", "tcp/127.0.0.1:0"))
    cfg.write_text(cfg_text.replace('config_file = "zenoh.json5"', f'config_file = "{zc}"'))
    logs = out / f"logs-{encoding}-{len(list(out.glob('logs-*')))}"
    logs.mkdir()
    robot = f"bls{os.getpid() % 100000}"
    subprocess.run([sys.executable, "-m", "kpid", "run", "--config", str(cfg), "--robot", robot, "--demo", "winch",
                    "--duration", str(duration), "--log-dir", str(logs), "--quiet"], check=False, cwd=ROOT)
    files = sorted(logs.glob("*.mcap"))
    if not files:
        raise SystemExit(f"no log written in {logs}")
    return files[0]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("logs", nargs="*", type=Path, help="MCAP logs to report")
    ap.add_argument("--run", action="store_true", help="run the winch demo per encoding, then report")
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--encodings", nargs="+", default=["cdr", "json"], choices=["cdr", "json"])
    ap.add_argument("--json", action="store_true", help="print JSON")
    args = ap.parse_args(argv)
    paths = list(args.logs)
    if args.run:
        out = Path(tempfile.mkdtemp(prefix="kpid-logsize-"))
        for _ in range(args.repeat):
            for e in args.encodings:
                paths.append(run(e, args.duration, out))
    if not paths:
        ap.error("give logs or --run")
    res = [analyse(p) for p in paths]
    if args.json:
        print(json.dumps(res, indent=1))
        return 0
    for r in res:
        print(f"{r['file']}\n  {r['duration_s']} s, file {r['file_mb_per_min']} MB/min "
              f"({r['file_mb_per_min_at_500hz']} MB/min with the 500 Hz channels at 500 Hz), logger drain "
              f"{r['drain_cpu_s_per_s']} CPU-s/s, ring drops {r['ring_dropped']}")
        for t, c in r["channels"].items():
            print(f"    {t:24s} {c['encoding']:5s} {c['rate_hz']:7.1f} Hz  {c['avg_bytes']:6d} B  {c['mb_per_min']:6.2f} MB/min")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
