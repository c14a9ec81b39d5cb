#!/usr/bin/env python3
"""Memory per idle keep-alive connection, plain and TLS: starts `wikaf serve` (plain, then with a
self-signed certificate made here), opens N connections that each send one GET /livez and then
stay open, and prints one benchmark table row per mode from the server's RSS before and after.
Used by scripts/bench.sh. Every server binds 127.0.0.1 and is stopped at the end.

Usage: tls_memory.py WIKAF_BINARY [N]
"""
import os, re, resource, socket, ssl, subprocess, sys, tempfile, time

wikaf, n = sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 1000
soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
resource.setrlimit(resource.RLIMIT_NOFILE, (hard, hard))
n = min(n, hard // 2 - 100)  # this process and the server each hold one descriptor per connection


def rss_kb(pid):
    return int(re.search(r"VmRSS:\s+(\d+)", open(f"/proc/{pid}/status").read()).group(1))


def measure(tmp, tls):
    db = os.path.join(tmp, "tls.db" if tls else "plain.db")
    args = [wikaf, "serve", "--listen", "127.0.0.1:0", "--db", db, "--exit-with-parent", "--log-level", "warn",
            "--keep-alive-timeout-s", "120", "--max-connections-per-address", str(n + 10)]
    if tls:
        args += ["--tls-cert", os.path.join(tmp, "cert.pem"), "--tls-key", os.path.join(tmp, "key.pem")]
    server = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        port = None
        while port is None:
            m = re.search(r"listening on https?://127\.0\.0\.1:(\d+)", server.stdout.readline())
            port = int(m.group(1)) if m else None
        ctx = ssl.create_default_context(cafile=os.path.join(tmp, "cert.pem"))
        ctx.check_hostname = False
        time.sleep(0.5)
        before = rss_kb(server.pid)
        held = []
        for _ in range(n):
            s = socket.create_connection(("127.0.0.1", port))
            if tls:
                s = ctx.wrap_socket(s, server_hostname="127.0.0.1")
            s.sendall(b"GET /livez HTTP/1.1\r\nHost: x\r\n\r\n")
            s.recv(4096)
            held.append(s)
        time.sleep(1.0)
        after = rss_kb(server.pid)
        what = f"{n} idle keep-alive connections after one request each, {'TLS 1.3 (RSA 2048)' if tls else 'plain'}"
        print(f"| front door | {what} | server RSS {before / 1024:.1f} -> {after / 1024:.1f} MB: "
              f"{(after - before) / n:.1f} KB per connection | - |")
        for s in held:
            s.close()
    finally:
        server.terminate()
        server.wait()


with tempfile.TemporaryDirectory() as tmp:
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1", "-subj", "/CN=127.0.0.1",
                    "-keyout", os.path.join(tmp, "key.pem"), "-out", os.path.join(tmp, "cert.pem")],
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    measure(tmp, False)
    measure(tmp, True)
