#!/usr/bin/env python3
"""Latency of GET .../stations/{id} while two clients fetch a whole-network
view (reliability, the station list or an export) without pause.

A whole-network view is built from every station or every traverse (140 ms
for the reliability of the 21,620-parameter survey); built on one of the
runtime's threads, it held that thread and the station reads queued behind
it. Run against a server holding a network:

    python3 benches/heavy_reads.py http://127.0.0.1:8080/v1/networks/NAME [VIEW]

VIEW is the path under the network (`reliability`, `stations`,
`export?format=geojson`); without it the reads run alone. Prints the station
reads' p50, p99 and largest latency, ms, over 12 s (one read every 10 ms).
"""
import json
import sys
import threading
import time
import urllib.request

SECONDS = 12


def main():
    base = sys.argv[1]
    heavy = sys.argv[2] if len(sys.argv) > 2 else None
    stations = json.load(urllib.request.urlopen(base + "/stations"))
    ids = [s["station"] for s in stations][::50]
    stop = time.time() + SECONDS
    heavy_ms = []

    def hammer():
        while time.time() < stop:
            t = time.perf_counter()
            urllib.request.urlopen(base + "/" + heavy).read()
            heavy_ms.append((time.perf_counter() - t) * 1e3)

    threads = [threading.Thread(target=hammer) for _ in range(2)] if heavy else []
    for th in threads:
        th.start()
    lat = []
    k = 0
    while time.time() < stop:
        t = time.perf_counter()
        urllib.request.urlopen(base + "/stations/" + ids[k % len(ids)]).read()
        lat.append((time.perf_counter() - t) * 1e3)
        k += 1
        time.sleep(0.01)
    for th in threads:
        th.join()
    lat.sort()

    def p(q):
        return lat[min(len(lat) - 1, int(q * len(lat)))]

    heavy_ms.sort()
    median = heavy_ms[len(heavy_ms) // 2] if heavy_ms else float("nan")
    print(
        f"view {heavy or '-'}: {len(lat)} station reads, p50 {p(0.5):.2f} / "
        f"p99 {p(0.99):.2f} / max {lat[-1]:.1f} ms; {len(heavy_ms)} views, "
        f"median {median:.0f} ms"
    )


if __name__ == "__main__":
    main()
