#!/usr/bin/env python3
"""Run a command and report its peak anonymous and total resident memory.

Usage: tools/peak_rss.py COMMAND [ARGS...]

Polls /proc/PID/status every 20 ms (VmHWM gives the kernel's own peak of total
RSS; RssAnon has no kernel peak, so it is sampled). Prints one JSON line on
stderr: peak_rss_anon_mib, vm_hwm_mib, seconds, exit code.
"""
import json, subprocess, sys, time

def status(pid):
    out = {}
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                k, _, v = line.partition(":")
                if k in ("RssAnon", "VmHWM", "RssFile"):
                    out[k] = int(v.split()[0])  # kB
    except OSError:
        pass
    return out

start = time.time()
p = subprocess.Popen(sys.argv[1:])
peak_anon = peak_file = hwm = 0
while p.poll() is None:
    s = status(p.pid)
    peak_anon = max(peak_anon, s.get("RssAnon", 0))
    peak_file = max(peak_file, s.get("RssFile", 0))
    hwm = max(hwm, s.get("VmHWM", 0))
    time.sleep(0.02)
print(json.dumps({
    "peak_rss_anon_mib": round(peak_anon / 1024, 1),
    "peak_rss_file_mib": round(peak_file / 1024, 1),
    "vm_hwm_mib": round(hwm / 1024, 1),
    "seconds": round(time.time() - start, 2),
    "exit": p.returncode,
}), file=sys.stderr)
sys.exit(p.returncode)
