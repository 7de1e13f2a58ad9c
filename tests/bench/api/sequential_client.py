#!/usr/bin/env python3
"""A load client that knows only the wire formats: C connections, each sending N requests one at
a time and reading each answer before the next. `cellvisor` sends the JSON-RPC line
{"jsonrpc":"2.0","id":1,"method":"cell.state"}; `redis` sends an inline PING.

    sequential_client.py cellvisor|redis PORT N C
"""
import socket
import sys
import threading

REQUESTS = {
    "cellvisor": (b'{"jsonrpc":"2.0","id":1,"method":"cell.state"}\n', b'"result"'),
    "redis": (b"PING\r\n", b"+PONG"),
}


def main():
    target, port, n, conns = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
    request, expect = REQUESTS[target]
    failures = []

    def connection():
        with socket.create_connection(("127.0.0.1", port)) as s, s.makefile("rb") as f:
            for _ in range(n):
                s.sendall(request)
                line = f.readline()
                if expect not in line:
                    failures.append(line)
                    return

    threads = [threading.Thread(target=connection) for _ in range(conns)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if failures:
        sys.exit(f"sequential_client: unexpected answer {failures[0]!r}")


if __name__ == "__main__":
    main()
