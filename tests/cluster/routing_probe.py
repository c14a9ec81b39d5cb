#!/usr/bin/env python3
"""cluster.routing's probes through HAProxy, in one process each (a process per request is slow on a
loaded machine).

  routing_probe.py open URL KEY N         opens N sessions; prints "ID NODE" (the node that opened it)
  routing_probe.py nodes URL KEY ID...    per session "ID REST1 REST2 REST3 WS": the Wikaf-Node of
                                          GET /v1/sessions/ID, .../track?limit=1, .../track and of
                                          the WebSocket upgrade of .../ws ("-" when none)
  routing_probe.py kill SOCKET NODE PID   SIGKILLs PID, waits until HAProxy's stats socket shows NODE
                                          DOWN (10 s at most); prints the seconds it took, or exits 1
"""
import http.client
import json
import os
import signal
import socket
import sys
import time
import urllib.parse


def node_of(response_head):
    for line in response_head.split("\r\n")[1:]:
        name, _, value = line.partition(":")
        if name.strip().lower() == "wikaf-node":
            return value.strip()
    return "-"


def rest(url, method, path, key, body=None):
    u = urllib.parse.urlparse(url)
    c = http.client.HTTPConnection(u.hostname, u.port, timeout=20)
    headers = {"Authorization": "Bearer " + key}
    if body is not None:
        headers["Content-Type"] = "application/json"
    c.request(method, path, body=body, headers=headers)
    r = c.getresponse()
    data = r.read()
    node = r.getheader("Wikaf-Node") or "-"
    c.close()
    return r.status, data, node


def ws_node(url, key, session_id):
    """The Wikaf-Node of the upgrade's answer (the 101 or a refusal); the connection is then closed."""
    u = urllib.parse.urlparse(url)
    s = socket.create_connection((u.hostname, u.port), timeout=20)
    s.sendall((f"GET /v1/sessions/{session_id}/ws HTTP/1.1\r\nHost: {u.hostname}\r\n"
               "Upgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Version: 13\r\n"
               "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
               f"Authorization: Bearer {key}\r\n\r\n").encode())
    head = b""
    while b"\r\n\r\n" not in head:
        chunk = s.recv(4096)
        if not chunk:
            break
        head += chunk
    s.close()
    return node_of(head.decode(errors="replace"))


def stats(sock_path):
    s = socket.socket(socket.AF_UNIX)
    s.settimeout(5)
    s.connect(sock_path)
    s.sendall(b"show stat\n")
    data = b""
    while True:
        chunk = s.recv(65536)
        if not chunk:
            break
        data += chunk
    states = {}
    for line in data.decode().splitlines():
        f = line.split(",")
        if len(f) > 17 and f[0] == "wikaf_nodes" and f[1].startswith("node"):
            states[f[1]] = f[17]
    return states


def main():
    mode = sys.argv[1]
    if mode == "open":
        url, key, n = sys.argv[2], sys.argv[3], int(sys.argv[4])
        for _ in range(n):
            status, data, node = rest(url, "POST", "/v1/sessions", key, '{"origin":{"lat_deg":48.2,"lon_deg":16.37}}')
            if status != 201:
                print(f"open: {status} {data[:200]!r}", file=sys.stderr)
                return 1
            print(json.loads(data)["id"], node)
    elif mode == "nodes":
        url, key = sys.argv[2], sys.argv[3]
        for sid in sys.argv[4:]:
            seen = [rest(url, "GET", p, key)[2] for p in
                    (f"/v1/sessions/{sid}", f"/v1/sessions/{sid}/track?limit=1", f"/v1/sessions/{sid}/track")]
            print(sid, *seen, ws_node(url, key, sid))
    elif mode == "kill":
        sock_path, node, pid = sys.argv[2], sys.argv[3], int(sys.argv[4])
        t0 = time.monotonic()
        os.kill(pid, signal.SIGKILL)
        while time.monotonic() - t0 < 10:
            if stats(sock_path).get(node, "").startswith("DOWN"):
                print(f"{time.monotonic() - t0:.2f}")
                return 0
            time.sleep(0.02)
        return 1
    else:
        print(__doc__, file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
