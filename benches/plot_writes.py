#!/usr/bin/env python3
"""Plots where each traverse write's time went, from a server's debug log.

Run the benchmark with the server's log kept and its debug lines on:

    ISNET_SERVER_LOG=/tmp/server.log RUST_LOG=isnet=debug \
        ISNET_BENCH_SIZES=100k ISNET_BENCH_PEERS=0 cargo bench --bench ingest
    python3 benches/plot_writes.py /tmp/server.log docs/performance-100k-writes.svg

Each bar is one POST of a traverse, in the order posted: the engine
(update, relinearization and any batch refresh; "traverse adjusted and
summarized" engine_ms), the quality summary (summary_ms) and the rest of the
server's handling ("traverse ingested" ms less both). Writes whose
cofactors were refreshed by a batch re-solve are marked. The benchmark
appends to the log, so only the last server's writes (from the last
"listening" line on) are drawn. Standard library only, so that it runs
wherever the benchmark does.
"""

import re
import sys

FIELD = re.compile(r"(\w+)=(\"[^\"]*\"|\S+)")


def fields(line):
    return {k: v.strip('"') for k, v in FIELD.findall(line)}


def writes(path):
    out, refreshed = [], False
    current = None
    with open(path, encoding="utf-8") as f:
        for line in f:
            if "isnet::http::server: listening" in line:
                # A new server: the log was appended to; start again.
                out, refreshed, current = [], False, None
            elif "cofactors refreshed by a batch re-solve" in line:
                refreshed = True
            elif "traverse adjusted and summarized" in line:
                v = fields(line)
                current = {
                    "id": v["traverse"],
                    "engine": float(v["engine_ms"]),
                    "summary": float(v["summary_ms"]),
                    "refreshed": refreshed,
                }
                refreshed = False
            elif "traverse ingested" in line and current is not None:
                v = fields(line)
                current["total"] = float(v["ms"])
                out.append(current)
                current = None
    return out


def svg(ws, title):
    width, height, left, bottom, top = 900, 380, 60, 50, 40
    plot_w, plot_h = width - left - 20, height - bottom - top
    peak = max(w["total"] for w in ws)
    scale = 200.0
    while scale < peak:
        scale += 200.0
    bar = plot_w / len(ws)
    y = lambda ms: top + plot_h * (1 - ms / scale)
    parts = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
        'font-family="sans-serif" font-size="12">',
        f'<rect width="{width}" height="{height}" fill="white"/>',
        f'<text x="{left}" y="22" font-size="14">{title}</text>',
    ]
    for ms in range(0, int(scale) + 1, 200):
        parts.append(
            f'<line x1="{left}" y1="{y(ms):.1f}" x2="{left + plot_w}" y2="{y(ms):.1f}" '
            'stroke="#ddd"/>'
        )
        parts.append(
            f'<text x="{left - 6}" y="{y(ms) + 4:.1f}" text-anchor="end">{ms}</text>'
        )
    colours = [("engine", "#4477aa"), ("summary", "#ee7733"), ("rest", "#bbbbbb")]
    for i, w in enumerate(ws):
        x = left + i * bar
        rest = max(w["total"] - w["engine"] - w["summary"], 0.0)
        base = 0.0
        for key, colour in colours:
            ms = rest if key == "rest" else w[key]
            parts.append(
                f'<rect x="{x:.2f}" y="{y(base + ms):.2f}" width="{max(bar - 0.3, 0.5):.2f}" '
                f'height="{y(base) - y(base + ms):.2f}" fill="{colour}"/>'
            )
            base += ms
        if w["refreshed"]:
            parts.append(
                f'<circle cx="{x + bar / 2:.2f}" cy="{y(base) - 5:.2f}" r="2" fill="#cc3311"/>'
            )
    last10 = sorted(w["total"] for w in ws[-10:])
    # The bench's last-10 median of ten is the upper of the two middle
    # values (benches/ingest.rs, `percentile(.., 0.5)` rounds 4.5 up), here
    # of the server's own times, which leave out the client's share.
    median = last10[len(last10) // 2]
    parts.append(
        f'<line x1="{left}" y1="{y(500):.1f}" x2="{left + plot_w}" y2="{y(500):.1f}" '
        'stroke="#228833" stroke-dasharray="6,3"/>'
    )
    parts.append(
        f'<text x="{left + plot_w - 4}" y="{y(500) - 5:.1f}" text-anchor="end" '
        f'fill="#228833">goal 500 ms; last-10 median (upper, server side) {median:.0f} ms</text>'
    )
    # Where the traverse ids change family (N-S to E-W), and the legend.
    for i in range(1, len(ws)):
        if ws[i]["id"][:2] != ws[i - 1]["id"][:2]:
            x = left + i * bar
            parts.append(
                f'<line x1="{x:.1f}" y1="{top}" x2="{x:.1f}" y2="{top + plot_h}" '
                'stroke="#333" stroke-dasharray="2,2"/>'
            )
            parts.append(
                f'<text x="{x + 4:.1f}" y="{top + 12}">{ws[i]["id"][:2]} routes from here</text>'
            )
    parts.append(
        f'<text x="{left}" y="{height - 28}">traverse POSTs in the order posted '
        f"({len(ws)}); ms</text>"
    )
    lx = left
    for key, colour in colours + [("batch refresh of the cofactors", "#cc3311")]:
        label = {
            "engine": "engine (update, relinearization, refresh)",
            "summary": "quality summary",
            "rest": "rest of the request",
        }.get(key, key)
        parts.append(f'<rect x="{lx}" y="{height - 18}" width="10" height="10" fill="{colour}"/>')
        parts.append(f'<text x="{lx + 14}" y="{height - 9}">{label}</text>')
        lx += 14 + 7.2 * len(label) + 18
    parts.append("</svg>")
    return "\n".join(parts) + "\n"


def main():
    if len(sys.argv) < 3:
        sys.exit("usage: plot_writes.py SERVER_LOG OUT.svg [TITLE]")
    ws = writes(sys.argv[1])
    if not ws:
        sys.exit("no timed traverse writes in the log (RUST_LOG=isnet=debug?)")
    title = sys.argv[3] if len(sys.argv) > 3 else "Each traverse POST over HTTP, and where its time went"
    with open(sys.argv[2], "w", encoding="utf-8") as f:
        f.write(svg(ws, title))
    print(f"{len(ws)} writes, {sum(w['refreshed'] for w in ws)} refreshed")


if __name__ == "__main__":
    main()
