//! The UDP socket: the one place in the crate outside `rt` and `ipc` that touches the OS
//! (UDP sockets are I/O like iceoryx2's ports). Everything else in [`crate::bridge`] and the
//! bridge and fake-driver processes goes through [`UdpPort`].
//!
//! One unconnected socket bound to the local address, sending to one configured peer. It is
//! left unconnected on purpose: a connected UDP socket makes the kernel drop other senders'
//! datagrams silently, and the bridge must *count* datagrams from a wrong peer. So every
//! receive reports whether the source was the peer, and the caller drops the others.
//!
//! No `unsafe`; nothing here allocates after [`UdpPort::bind`] (`recv_from` and `send_to`
//! use stack addresses; a changed read timeout is one `setsockopt`).

use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::time::Duration;

/// Why the socket could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum BindError {
    /// `bind(2)` failed (address in use, not an address of this host or namespace, …).
    #[error("cannot bind UDP {addr}: {source}")]
    Bind {
        /// The local address.
        addr: SocketAddr,
        /// The cause.
        source: io::Error,
    },
}

/// Why a receive failed (other than a timeout, which is not an error).
#[derive(Debug, thiserror::Error)]
#[error("UDP receive on {local}: {source}")]
pub struct RecvError {
    /// The local address.
    pub local: SocketAddr,
    /// The cause.
    pub source: io::Error,
}

/// Why a send failed.
#[derive(Debug, thiserror::Error)]
#[error("UDP send to {peer}: {source}")]
pub struct SendError {
    /// The peer.
    pub peer: SocketAddr,
    /// The cause.
    pub source: io::Error,
}

/// What one receive got.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Received {
    /// A datagram of `len` bytes (at most the buffer's length) from `from`.
    Datagram {
        /// Bytes written into the buffer.
        len: usize,
        /// Whether it came from the configured peer.
        from_peer: bool,
    },
    /// Nothing arrived within the timeout (or the wait was interrupted by a signal).
    Timeout,
}

/// A bound UDP socket and the one peer it talks to.
#[derive(Debug)]
pub struct UdpPort {
    sock: UdpSocket,
    local: SocketAddr,
    peer: SocketAddr,
    timeout: Option<Duration>,
    nonblocking: bool,
}

impl UdpPort {
    /// Bind `local` and talk to `peer`. Receives block until [`UdpPort::recv`]'s timeout.
    pub fn bind(local: SocketAddr, peer: SocketAddr) -> Result<Self, BindError> {
        let e = |source| BindError::Bind {
            addr: local,
            source,
        };
        let sock = UdpSocket::bind(local).map_err(e)?;
        let local = sock.local_addr().map_err(e)?;
        sock.set_read_timeout(None).map_err(e)?;
        Ok(Self {
            sock,
            local,
            peer,
            timeout: None,
            nonblocking: false,
        })
    }

    /// The bound address (with the port the system chose, if the config said 0).
    pub fn local_addr(&self) -> SocketAddr {
        self.local
    }

    /// The peer.
    pub fn peer(&self) -> SocketAddr {
        self.peer
    }

    /// Wait up to `timeout` (at least 1 µs) for one datagram into `buf`. A datagram longer
    /// than `buf` is truncated to it, so give a buffer longer than any valid datagram.
    ///
    /// The kernel rounds the timeout up to its timer tick (4 ms at HZ = 250), so this is for
    /// waits whose length does not matter (the bridge waiting for the driver to speak); a wait
    /// that must end at a deadline polls [`UdpPort::try_recv`] against the clock instead.
    pub fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> Result<Received, RecvError> {
        let err = |local, source| RecvError { local, source };
        if self.nonblocking {
            self.sock
                .set_nonblocking(false)
                .map_err(|e| err(self.local, e))?;
            self.nonblocking = false;
        }
        let t = Some(timeout.max(Duration::from_micros(1)));
        if t != self.timeout {
            self.sock.set_read_timeout(t).map_err(|source| RecvError {
                local: self.local,
                source,
            })?;
            self.timeout = t;
        }
        self.receive(buf)
    }

    /// One datagram into `buf` if one is queued, without waiting ([`Received::Timeout`] if
    /// none is). The first call after [`UdpPort::recv`] switches the socket to non-blocking
    /// (one system call); after that each call is one `recvfrom`.
    pub fn try_recv(&mut self, buf: &mut [u8]) -> Result<Received, RecvError> {
        if !self.nonblocking {
            self.sock
                .set_nonblocking(true)
                .map_err(|source| RecvError {
                    local: self.local,
                    source,
                })?;
            self.nonblocking = true;
        }
        self.receive(buf)
    }

    fn receive(&mut self, buf: &mut [u8]) -> Result<Received, RecvError> {
        match self.sock.recv_from(buf) {
            Ok((len, from)) => Ok(Received::Datagram {
                len,
                from_peer: from == self.peer,
            }),
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock
                        | io::ErrorKind::TimedOut
                        | io::ErrorKind::Interrupted
                ) =>
            {
                Ok(Received::Timeout)
            }
            // An ICMP error queued by an earlier send (some stacks report them on unconnected
            // sockets too): nothing was received.
            Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => Ok(Received::Timeout),
            Err(source) => Err(RecvError {
                local: self.local,
                source,
            }),
        }
    }

    /// Send `bytes` to the peer as one datagram. A peer that is not listening is not an
    /// error (UDP has no connection); a refused send is reported as sent.
    pub fn send(&self, bytes: &[u8]) -> Result<(), SendError> {
        match self.sock.send_to(bytes, self.peer) {
            Ok(_) => Ok(()),
            Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => Ok(()),
            Err(source) => Err(SendError {
                peer: self.peer,
                source,
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn any() -> SocketAddr {
        "127.0.0.1:0".parse().unwrap()
    }

    #[test]
    fn peers_are_told_apart_and_timeouts_are_not_errors() {
        let a0 = UdpSocket::bind(any()).unwrap();
        let a_addr = a0.local_addr().unwrap();
        drop(a0);
        let mut b = UdpPort::bind(any(), a_addr).unwrap();
        let a = UdpPort::bind(a_addr, b.local_addr()).unwrap();
        let stranger = UdpSocket::bind(any()).unwrap();
        let mut buf = [0u8; 16];
        assert_eq!(
            b.recv(&mut buf, Duration::from_millis(1)).unwrap(),
            Received::Timeout
        );
        a.send(b"hello").unwrap();
        assert_eq!(
            b.recv(&mut buf, Duration::from_secs(5)).unwrap(),
            Received::Datagram {
                len: 5,
                from_peer: true
            }
        );
        stranger.send_to(b"x", b.local_addr()).unwrap();
        assert_eq!(
            b.recv(&mut buf, Duration::from_secs(5)).unwrap(),
            Received::Datagram {
                len: 1,
                from_peer: false
            }
        );
        assert_eq!(b.try_recv(&mut buf).unwrap(), Received::Timeout);
        a.send(b"again").unwrap();
        let start = std::time::Instant::now();
        loop {
            match b.try_recv(&mut buf).unwrap() {
                Received::Timeout => assert!(start.elapsed() < Duration::from_secs(5)),
                r => {
                    assert_eq!(
                        r,
                        Received::Datagram {
                            len: 5,
                            from_peer: true
                        }
                    );
                    break;
                }
            }
        }
        assert_eq!(
            b.recv(&mut buf, Duration::from_millis(1)).unwrap(),
            Received::Timeout,
            "blocking again"
        );
        assert!(UdpPort::bind(a_addr, any()).is_err(), "address in use");
    }
}
