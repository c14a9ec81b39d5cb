#!/usr/bin/env python3
"""Idle phone connections against a cluster (issue 19; docs/scaling.md, scripts/bench_cluster.sh).

Opens N keep-alive HTTP/1.1 connections to HAProxy, from the loopback addresses 127.0.0.2 ..
127.0.0.9 (as phones behind a few carrier NATs), each sending one request (GET /livez) and then
staying idle; every --every-s seconds each sends another one on the same connection, spread evenly
(a phone that reports now and then). Meanwhile it reads, from each node's metrics, how many
connections the nodes hold (wikaf_connections_open), and HAProxy's resident memory. Prints rows of
the bench table ("| cluster | what | result | target |") and asserts nothing.

Usage: idle_phones.py --url http://127.0.0.1:PORT --metrics URL[,URL...] --haproxy-pid PID
                      [--connections 5000] [--seconds 60] [--every-s 20]
"""
import argparse
import asyncio
import resource
import time
import urllib.request

REQUEST = b"GET /livez HTTP/1.1\r\nHost: wikaf\r\nUser-Agent: idle-phone\r\n\r\n"


async def read_answer(reader):
    """Reads one HTTP answer (headers and a Content-Length body); its status, or 0."""
    head = await reader.readuntil(b"\r\n\r\n")
    lines = head.split(b"\r\n")
    status = int(lines[0].split()[1])
    length = 0
    for line in lines[1:]:
        if line.lower().startswith(b"content-length:"):
            length = int(line.split(b":", 1)[1])
    if length:
        await reader.readexactly(length)
    return status


class Phone:
    def __init__(self, index):
        self.index = index
        self.latencies_s = []
        self.errors = 0
        self.open = False


async def request(reader, writer):
    """One GET /livez on the connection; its latency in s, or None if not answered 200."""
    sent = time.monotonic()
    writer.write(REQUEST)
    await writer.drain()
    status = await read_answer(reader)
    return time.monotonic() - sent if status == 200 else None


async def phone(p, phones, host, port, every_s, start_s, end_s):
    source = "127.0.0.%d" % (2 + p.index % 8)
    try:
        reader, writer = await asyncio.open_connection(host, port, local_addr=(source, 0))
        p.open = True
        if await request(reader, writer) is None:  # the first at once; not counted
            p.errors += 1
        # Then one every every_s on the same connection, the phones spread evenly over it.
        due = start_s + every_s * p.index / max(1, phones)
        while due < end_s:
            await asyncio.sleep(max(0.0, due - time.monotonic()))
            latency_s = await request(reader, writer)
            if latency_s is None:
                p.errors += 1
            else:
                p.latencies_s.append(latency_s)
            due += every_s
        writer.close()
    except (OSError, asyncio.IncompleteReadError, ValueError, IndexError):
        p.errors += 1
        p.open = False


def node_connections(urls):
    total = 0
    for url in urls:
        try:
            with urllib.request.urlopen(url, timeout=5) as r:
                for line in r.read().decode().splitlines():
                    if line.startswith("wikaf_connections_open "):
                        total += int(float(line.split()[1]))
        except OSError:
            return -1
    return total


def rss_kib(pid):
    try:
        with open("/proc/%d/status" % pid) as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


def percentile(values, q):
    if not values:
        return 0.0
    v = sorted(values)
    return v[min(len(v) - 1, int(q * len(v)))]


async def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--url", required=True)
    ap.add_argument("--metrics", required=True, help="the nodes' metrics URLs, comma-separated")
    ap.add_argument("--haproxy-pid", type=int, required=True)
    ap.add_argument("--connections", type=int, default=5000)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--every-s", type=float, default=20.0)
    a = ap.parse_args()
    hostport = a.url.split("//", 1)[1].rstrip("/")
    host, port = hostport.rsplit(":", 1)
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    resource.setrlimit(resource.RLIMIT_NOFILE, (hard, hard))
    metrics = a.metrics.split(",")
    rss0_kib = rss_kib(a.haproxy_pid)
    nodes0 = node_connections(metrics)
    now = time.monotonic()
    start_s = now + 10.0  # latencies once every phone has connected and sent its first request
    end_s = start_s + a.seconds
    phones = [Phone(i) for i in range(a.connections)]
    tasks = [asyncio.create_task(phone(p, a.connections, host, int(port), a.every_s, start_s, end_s)) for p in phones]
    # Node connections and HAProxy's memory while every phone holds its connection.
    samples = []
    while time.monotonic() < end_s - 1:
        await asyncio.sleep(min(5.0, max(0.1, end_s - 1 - time.monotonic())))
        if time.monotonic() >= start_s:
            samples.append((sum(p.open for p in phones), node_connections(metrics), rss_kib(a.haproxy_pid)))
    await asyncio.gather(*tasks)
    latencies = [t for p in phones for t in p.latencies_s]
    errors = sum(p.errors for p in phones)
    held = max((s[0] for s in samples), default=0)
    node_max = max((s[1] for s in samples), default=-1)
    rss_max_kib = max((s[2] for s in samples), default=0)
    n = a.connections
    print("| cluster | idle phones: %d keep-alive connections through HAProxy, one request each every %.0f s, "
          "%.0f s: connections held / answers / errors | %d / %d / %d | - |" % (n, a.every_s, a.seconds, held,
                                                                           len(latencies), errors))
    print("| cluster | idle phones: the nodes' connections meanwhile (wikaf_connections_open, all nodes; before: %d) "
          "| at most %d | - |" % (nodes0, node_max))
    print("| cluster | idle phones: HAProxy resident memory (before %.1f MiB) | %.1f MiB, %.1f KiB a connection | - |" %
          (rss0_kib / 1024.0, rss_max_kib / 1024.0, (rss_max_kib - rss0_kib) / max(1, n)))
    print("| cluster | idle phones: a request on an idle connection, p50 / p99 / max | %.1f / %.1f / %.1f ms | - |" %
          (percentile(latencies, 0.5) * 1e3, percentile(latencies, 0.99) * 1e3,
           (max(latencies) if latencies else 0.0) * 1e3))


if __name__ == "__main__":
    asyncio.run(main())
