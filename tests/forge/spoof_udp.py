#!/usr/bin/env python3
"""Send UDP datagrams with a forged source address (127.0.0.1:SRC_PORT) to 127.0.0.1:DST_PORT.

Used by tests/forged_datagrams.rs: a separate sender that spoofs the driver's address, as a
forger on a real network can. A raw socket with IP_HDRINCL (root, or CAP_NET_RAW); exits 77
when raw sockets are refused, so the test can say why it skips.

    spoof_udp.py SRC_PORT DST_PORT HEX [HEX ...]   # one datagram per HEX payload
"""
import socket
import struct
import sys


def main() -> int:
    src, dst = int(sys.argv[1]), int(sys.argv[2])
    try:
        s = socket.socket(socket.AF_INET, socket.SOCK_RAW, socket.IPPROTO_RAW)
        s.setsockopt(socket.IPPROTO_IP, socket.IP_HDRINCL, 1)
    except PermissionError as e:
        print(f"raw sockets refused: {e}", file=sys.stderr)
        return 77
    lo = socket.inet_aton("127.0.0.1")
    for i, h in enumerate(sys.argv[3:]):
        payload = bytes.fromhex(h)
        udp = struct.pack("!HHHH", src, dst, 8 + len(payload), 0) + payload  # checksum 0: none
        total = 20 + len(udp)
        # Version 4, IHL 5; the kernel fills in the header checksum.
        ip = struct.pack("!BBHHHBBH4s4s", 0x45, 0, total, 0x4000 + i, 0, 64, socket.IPPROTO_UDP, 0, lo, lo)
        s.sendto(ip + udp, ("127.0.0.1", 0))
    return 0


if __name__ == "__main__":
    sys.exit(main())
