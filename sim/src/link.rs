//! The I/O shell for MAVLink links: UDP (listening with a peer table, or
//! sending to a fixed peer) and serial. Each link forwards decoded frames to
//! one channel and sends raw frames where it is told.

use crate::wire::{decode_frames, Address, Frame, RawFrame, StreamDecoder};
use mavlink::dialects::common::MavMessage;
use mavlink::error::MessageReadError;
use mavlink::MavHeader;
use std::collections::HashMap;
use std::io::Write;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use tokio::net::{TcpListener, TcpStream, UdpSocket};
use tokio::sync::mpsc;

/// The signing timestamp of the wall clock now ([`crate::signing`]).
pub fn signing_now() -> u64 {
    let us =
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_micros() as u64).unwrap_or(0);
    crate::signing::timestamp_from_unix_us(us)
}

/// Who sent a frame, within one link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Peer {
    Udp(SocketAddr),
    Serial,
    /// One connection of a TCP link, numbered from 1 as they come.
    Tcp(u32),
}

/// One decoded frame and where it came from.
#[derive(Debug, Clone)]
pub struct Incoming {
    pub link: usize,
    pub peer: Peer,
    pub header: MavHeader,
    pub msg: MavMessage,
    /// The frame's bytes (for the signature check and the .tlog).
    pub raw: RawFrame,
    /// The real id of a command the dialect does not know ([`Frame::unknown_command`]).
    pub unknown_command: Option<u16>,
}

impl Incoming {
    fn new(link: usize, peer: Peer, f: Frame) -> Self {
        Incoming { link, peer, header: f.header, msg: f.msg, raw: f.raw, unknown_command: f.unknown_command }
    }
}

/// Most peers one listening UDP link keeps (oldest dropped first).
pub const MAX_PEERS: usize = 16;
/// A peer of a listening link silent for this long is dropped: it gets no
/// more telemetry until it sends again. A ground station sends its
/// HEARTBEAT every second; this is long enough for a script that only
/// listens for a while after its last command.
pub const PEER_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(60);

/// The peers of a listening UDP link and when each was last heard (pure:
/// the time is passed in).
#[derive(Debug, Default)]
pub struct Peers(HashMap<SocketAddr, std::time::Instant>);

impl Peers {
    /// `from` sent a datagram at `now`; a new peer beyond [`MAX_PEERS`]
    /// pushes out the one heard from longest ago.
    pub fn seen(&mut self, from: SocketAddr, now: std::time::Instant) {
        if !self.0.contains_key(&from) && self.0.len() >= MAX_PEERS {
            if let Some(oldest) = self.0.iter().min_by_key(|(_, t)| **t).map(|(a, _)| *a) {
                self.0.remove(&oldest);
            }
        }
        self.0.insert(from, now);
    }

    /// The peers heard within [`PEER_TIMEOUT`] of `now`; the others are dropped.
    pub fn live(&mut self, now: std::time::Instant) -> Vec<SocketAddr> {
        self.0.retain(|_, t| now.saturating_duration_since(*t) <= PEER_TIMEOUT);
        self.0.keys().cloned().collect()
    }
}

enum Kind {
    /// A bound socket answering its peers; with `remote`, also sending to
    /// that address from the start, heard from or not.
    UdpIn {
        sock: Arc<UdpSocket>,
        peers: Arc<Mutex<Peers>>,
        remote: Option<SocketAddr>,
    },
    UdpOut {
        sock: Arc<UdpSocket>,
    },
    Serial {
        tx: std::sync::mpsc::Sender<Vec<u8>>,
    },
    /// A TCP link's live connections (one for a client, any number for a server).
    Tcp {
        conns: Conns,
        listening: Option<SocketAddr>,
    },
}

/// The live connections of a TCP link, by number.
type Conns = Arc<Mutex<Vec<(u32, Arc<TcpStream>)>>>;

/// An open link.
pub struct Link {
    pub index: usize,
    pub address: Address,
    kind: Kind,
}

/// How long a UDP link keeps polling its socket after a datagram before it
/// sleeps in the kernel again. A lockstep peer answers within microseconds,
/// and waking a sleeping core costs tens of them on a virtual machine (the
/// two processes of a lockstep pair on two cores ran at 65x real time
/// instead of 600x): polling keeps the core awake for the answer. Between
/// polls the thread yields its core to any other runnable process, and a
/// link polls only while its peer answers within this time: a real-time
/// plant (10 ms apart) or a crowded host (many lockstep pairs per core)
/// makes it sleep at once, as a link that never polls.
pub const PLANT_LINK_POLL: std::time::Duration = std::time::Duration::from_micros(200);

/// [`PLANT_LINK_POLL`], or `PLANAR_LINK_POLL_US` from the environment
/// (0: never poll, as on a host shared with other busy work).
pub fn plant_link_poll() -> std::time::Duration {
    std::env::var("PLANAR_LINK_POLL_US")
        .ok()
        .and_then(|v| v.parse::<u64>().ok())
        .map_or(PLANT_LINK_POLL, std::time::Duration::from_micros)
}

/// When a link last received, and how long it had waited for it.
struct PollState {
    last: std::time::Instant,
    gap: std::time::Duration,
}

impl PollState {
    fn new() -> Self {
        Self { last: std::time::Instant::now(), gap: std::time::Duration::MAX }
    }
}

/// Receive one datagram; while datagrams come less than `poll` apart, poll
/// for the next one for up to `poll` before waiting on the socket (see
/// [`PLANT_LINK_POLL`]).
async fn recv_polling(
    sock: &UdpSocket,
    buf: &mut [u8],
    poll: std::time::Duration,
    st: &mut PollState,
) -> std::io::Result<(usize, SocketAddr)> {
    // Let the others run before reading again: the consumer of the last
    // datagram runs at once (a polling plant link would otherwise try the
    // socket and yield its core first, two system calls on the step's
    // critical path), and a burst on a link that does not poll (a ground
    // station's) never holds a plant state back for more than one datagram.
    tokio::task::yield_now().await;
    let polling = st.gap < poll;
    loop {
        match sock.try_recv_from(buf) {
            Ok(r) => {
                let now = std::time::Instant::now();
                st.gap = now - st.last;
                st.last = now;
                return Ok(r);
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                if polling && st.last.elapsed() < poll {
                    std::thread::yield_now();
                    tokio::task::yield_now().await;
                } else {
                    sock.readable().await?;
                }
            }
            Err(e) => return Err(e),
        }
    }
}

/// Bind a UDP socket; the error keeps the `std::io::Error` (its kind tells
/// a taken port, `AddrInUse`) under a line that names the address.
pub async fn bind_udp(hp: &str) -> anyhow::Result<UdpSocket> {
    UdpSocket::bind(hp).await.map_err(|e| anyhow::Error::new(e).context(format!("cannot bind udp {hp}")))
}

/// Whether an error from [`Link::open`] is a taken port.
pub fn is_addr_in_use(e: &anyhow::Error) -> bool {
    e.chain().any(|c| c.downcast_ref::<std::io::Error>().is_some_and(|io| io.kind() == std::io::ErrorKind::AddrInUse))
}

/// Write all of `bytes` to a TCP stream shared with its reader. A write
/// that does not finish within a second is an error (a peer that stopped
/// reading must not hold the loop).
async fn write_all(stream: &TcpStream, mut bytes: &[u8]) -> std::io::Result<()> {
    let deadline = tokio::time::Instant::now() + std::time::Duration::from_secs(1);
    while !bytes.is_empty() {
        match stream.try_write(bytes) {
            Ok(0) => return Err(std::io::ErrorKind::WriteZero.into()),
            Ok(n) => bytes = &bytes[n..],
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                tokio::time::timeout_at(deadline, stream.writable())
                    .await
                    .map_err(|_| std::io::Error::from(std::io::ErrorKind::TimedOut))??;
            }
            Err(e) => return Err(e),
        }
    }
    Ok(())
}

/// Forward the frames of one TCP connection until it closes (true) or
/// the daemon stops listening (false). While bytes come less than `poll`
/// apart, the socket is polled for up to `poll` ([`PLANT_LINK_POLL`]).
async fn read_tcp(
    index: usize,
    id: u32,
    stream: &TcpStream,
    incoming: &mpsc::Sender<Incoming>,
    poll: std::time::Duration,
) -> bool {
    let mut buf = vec![0u8; 65536];
    let mut decoder = StreamDecoder::default();
    let mut frames = Vec::new();
    let mut st = PollState::new();
    loop {
        // the frames just forwarded are handled before the next read (see recv_polling)
        tokio::task::yield_now().await;
        let polling = st.gap < poll;
        let n = loop {
            match stream.try_read(&mut buf) {
                Ok(n) => {
                    let now = std::time::Instant::now();
                    st.gap = now - st.last;
                    st.last = now;
                    break n;
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    if polling && st.last.elapsed() < poll {
                        std::thread::yield_now();
                        tokio::task::yield_now().await;
                    } else if stream.readable().await.is_err() {
                        return true;
                    }
                }
                Err(_) => return true,
            }
        };
        if n == 0 {
            return true;
        }
        decoder.push(&buf[..n], &mut frames);
        for f in frames.drain(..) {
            if incoming.send(Incoming::new(index, Peer::Tcp(id), f)).await.is_err() {
                return false;
            }
        }
    }
}

/// Read frames from a byte stream (a serial port) until `forward` returns
/// false. The crate's reader keeps a partial frame across the port's read
/// timeouts and skips bytes that are not one; at the end of the stream (a
/// closed pty, an unplugged adapter) or on another error it waits 20 ms
/// before it reads again, so a dead port never spins.
pub fn read_stream<R: std::io::Read>(reader: R, mut forward: impl FnMut(Frame) -> bool) {
    let mut reader = mavlink::MavlinkReader::new(reader);
    loop {
        match reader.read_any_raw_message::<MavMessage>() {
            Ok(raw) => {
                if let Some(f) = Frame::from_raw(raw) {
                    if !forward(f) {
                        return;
                    }
                }
            }
            Err(MessageReadError::Io(e)) if e.kind() == std::io::ErrorKind::TimedOut => continue,
            Err(MessageReadError::Io(_)) => std::thread::sleep(std::time::Duration::from_millis(20)),
            // A bad CRC or an unknown message: skipped.
            Err(_) => continue,
        }
    }
}

impl Link {
    /// Open `address` and start forwarding its frames into `incoming`.
    pub async fn open(index: usize, address: &Address, incoming: mpsc::Sender<Incoming>) -> anyhow::Result<Link> {
        Self::open_polling(index, address, incoming, std::time::Duration::ZERO).await
    }

    /// [`Link::open`], a UDP link polling for `poll` after each datagram
    /// (the plant link: [`PLANT_LINK_POLL`]).
    pub async fn open_polling(
        index: usize,
        address: &Address,
        incoming: mpsc::Sender<Incoming>,
        poll: std::time::Duration,
    ) -> anyhow::Result<Link> {
        let kind = match address {
            Address::UdpIn(hp) => Self::udp_bound(index, hp, None, incoming, poll).await?,
            Address::Udp { bind, remote } => {
                let r =
                    tokio::net::lookup_host(remote.as_str()).await.ok().and_then(|mut a| a.next()).ok_or_else(
                        || anyhow::anyhow!("udp remote `{remote}`: not an address this host can resolve"),
                    )?;
                Self::udp_bound(index, bind, Some(r), incoming, poll).await?
            }
            Address::UdpOut(hp) => {
                let sock = UdpSocket::bind("127.0.0.1:0").await?;
                let sock = if hp.starts_with("127.") || hp.starts_with("localhost") {
                    sock
                } else {
                    UdpSocket::bind("0.0.0.0:0").await?
                };
                sock.connect(hp).await.map_err(|e| anyhow::anyhow!("cannot reach udp {hp}: {e}"))?;
                let sock = Arc::new(sock);
                let s = sock.clone();
                tokio::spawn(async move {
                    let mut buf = vec![0u8; 65536];
                    let mut st = PollState::new();
                    loop {
                        // Errors (e.g. ICMP port unreachable before the peer is up) are retried.
                        let (n, from) = match recv_polling(&s, &mut buf, poll, &mut st).await {
                            Ok((n, a)) => (n, Peer::Udp(a)),
                            Err(_) => {
                                tokio::time::sleep(std::time::Duration::from_millis(5)).await;
                                continue;
                            }
                        };
                        for f in decode_frames(&buf[..n]) {
                            if incoming.send(Incoming::new(index, from, f)).await.is_err() {
                                return;
                            }
                        }
                    }
                });
                Kind::UdpOut { sock }
            }
            Address::Tcp(hp) => {
                let conns: Conns = Arc::default();
                let (c, hp) = (conns.clone(), hp.clone());
                tokio::spawn(async move {
                    let (mut id, mut waiting_said) = (0u32, false);
                    loop {
                        if incoming.is_closed() {
                            return;
                        }
                        match TcpStream::connect(hp.as_str()).await {
                            Ok(stream) => {
                                let _ = stream.set_nodelay(true);
                                id += 1;
                                waiting_said = false;
                                tracing::info!("tcp {hp}: connected");
                                let stream = Arc::new(stream);
                                c.lock().expect("connections").push((id, stream.clone()));
                                let more = read_tcp(index, id, &stream, &incoming, poll).await;
                                c.lock().expect("connections").retain(|(i, _)| *i != id);
                                if !more {
                                    return;
                                }
                                tracing::warn!("tcp {hp}: connection closed, reconnecting");
                            }
                            Err(e) if !waiting_said => {
                                tracing::info!("tcp {hp}: waiting for it to listen ({e})");
                                waiting_said = true;
                            }
                            Err(_) => {}
                        }
                        tokio::time::sleep(std::time::Duration::from_millis(200)).await;
                    }
                });
                Kind::Tcp { conns, listening: None }
            }
            Address::TcpIn(hp) => {
                let listener = TcpListener::bind(hp.as_str())
                    .await
                    .map_err(|e| anyhow::Error::new(e).context(format!("cannot listen on tcp {hp}")))?;
                let listening = listener.local_addr().ok();
                let conns: Conns = Arc::default();
                let c = conns.clone();
                tokio::spawn(async move {
                    let mut id = 0u32;
                    loop {
                        // the listener goes (its port free again) when nobody reads the link any more
                        let accepted = tokio::select! {
                            a = listener.accept() => a,
                            _ = incoming.closed() => return,
                        };
                        let Ok((stream, from)) = accepted else {
                            tokio::time::sleep(std::time::Duration::from_millis(20)).await;
                            continue;
                        };
                        let _ = stream.set_nodelay(true);
                        id += 1;
                        tracing::info!("tcp: connection {id} from {from}");
                        let stream = Arc::new(stream);
                        c.lock().expect("connections").push((id, stream.clone()));
                        let (c, inc, this) = (c.clone(), incoming.clone(), id);
                        tokio::spawn(async move {
                            read_tcp(index, this, &stream, &inc, poll).await;
                            c.lock().expect("connections").retain(|(i, _)| *i != this);
                            tracing::info!("tcp: connection {this} closed");
                        });
                        if incoming.is_closed() {
                            return;
                        }
                    }
                });
                Kind::Tcp { conns, listening }
            }
            Address::Serial { path, baud } => {
                let port = serialport::new(path, *baud)
                    .timeout(std::time::Duration::from_millis(50))
                    .open()
                    .map_err(|e| anyhow::anyhow!("cannot open serial {path}: {e}"))?;
                let reader = port.try_clone().map_err(|e| anyhow::anyhow!("serial {path}: {e}"))?;
                let mut writer = port;
                let (tx, rx) = std::sync::mpsc::channel::<Vec<u8>>();
                std::thread::spawn(move || {
                    while let Ok(bytes) = rx.recv() {
                        if writer.write_all(&bytes).is_err() {
                            return;
                        }
                    }
                });
                std::thread::spawn(move || {
                    read_stream(reader, |f| incoming.blocking_send(Incoming::new(index, Peer::Serial, f)).is_ok())
                });
                Kind::Serial { tx }
            }
        };
        Ok(Link { index, address: address.clone(), kind })
    }

    /// A UDP socket bound to `hp` that forwards what it hears and
    /// remembers who sent it; with `remote`, a peer that is always sent to.
    async fn udp_bound(
        index: usize,
        hp: &str,
        remote: Option<SocketAddr>,
        incoming: mpsc::Sender<Incoming>,
        poll: std::time::Duration,
    ) -> anyhow::Result<Kind> {
        let sock = Arc::new(bind_udp(hp).await?);
        let peers: Arc<Mutex<Peers>> = Arc::default();
        let (s, p) = (sock.clone(), peers.clone());
        tokio::spawn(async move {
            let mut buf = vec![0u8; 65536];
            let mut st = PollState::new();
            loop {
                let (n, from) = match recv_polling(&s, &mut buf, poll, &mut st).await {
                    Ok(r) => r,
                    // ICMP port unreachable from a remote nobody listens on yet
                    Err(_) => {
                        tokio::time::sleep(std::time::Duration::from_millis(5)).await;
                        continue;
                    }
                };
                if Some(from) != remote {
                    p.lock().expect("peer table").seen(from, std::time::Instant::now());
                }
                for f in decode_frames(&buf[..n]) {
                    if incoming.send(Incoming::new(index, Peer::Udp(from), f)).await.is_err() {
                        return;
                    }
                }
            }
        });
        Ok(Kind::UdpIn { sock, peers, remote })
    }

    /// Send raw bytes to `peer`, or to every known peer when `None`.
    /// Failures are dropped: a datagram link is lossy by nature.
    pub async fn send(&self, peer: Option<Peer>, bytes: &[u8]) {
        match &self.kind {
            Kind::UdpIn { sock, peers, remote } => {
                let targets: Vec<SocketAddr> = match peer {
                    Some(Peer::Udp(a)) => vec![a],
                    Some(Peer::Serial | Peer::Tcp(_)) => vec![],
                    None => {
                        let mut t = peers.lock().expect("peer table").live(std::time::Instant::now());
                        t.extend(*remote);
                        t
                    }
                };
                for t in targets {
                    let _ = sock.send_to(bytes, t).await;
                }
            }
            Kind::UdpOut { sock } => {
                // A refused send reports an ICMP error left by an earlier
                // datagram (sent before the peer was up), and this one did
                // not go out: send it again.
                if let Err(e) = sock.send(bytes).await {
                    if e.kind() == std::io::ErrorKind::ConnectionRefused {
                        let _ = sock.send(bytes).await;
                    }
                }
            }
            Kind::Serial { tx } => {
                let _ = tx.send(bytes.to_vec());
            }
            Kind::Tcp { conns, .. } => {
                let targets: Vec<Arc<TcpStream>> = conns
                    .lock()
                    .expect("connections")
                    .iter()
                    .filter(|(id, _)| peer.is_none() || peer == Some(Peer::Tcp(*id)))
                    .map(|(_, s)| s.clone())
                    .collect();
                for t in targets {
                    // an error closes the connection: its reader sees it and drops it
                    let _ = write_all(&t, bytes).await;
                }
            }
        }
    }

    /// The local address of a UDP link (for tests that bind port 0).
    pub fn local_addr(&self) -> Option<SocketAddr> {
        match &self.kind {
            Kind::UdpIn { sock, .. } | Kind::UdpOut { sock } => sock.local_addr().ok(),
            Kind::Serial { .. } => None,
            Kind::Tcp { listening: Some(a), .. } => Some(*a),
            Kind::Tcp { conns, .. } => {
                conns.lock().expect("connections").first().and_then(|(_, s)| s.local_addr().ok())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, Instant};

    /// A port at its end: every read returns 0 bytes.
    struct Eof(std::sync::Arc<std::sync::atomic::AtomicUsize>);

    impl std::io::Read for Eof {
        fn read(&mut self, _: &mut [u8]) -> std::io::Result<usize> {
            self.0.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            Ok(0)
        }
    }

    #[test]
    fn a_stream_at_its_end_does_not_spin() {
        let reads = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
        let r = reads.clone();
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let s = stop.clone();
        let t = std::thread::spawn(move || {
            // `forward` is never called at EOF, so the reader runs until the test ends it
            read_stream(Eof(r), |_| !s.load(std::sync::atomic::Ordering::Relaxed));
        });
        std::thread::sleep(Duration::from_millis(200));
        let n = reads.load(std::sync::atomic::Ordering::Relaxed);
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        drop(t); // detached: it sleeps between reads and dies with the test binary
                 // 200 ms at one read per 20 ms; a spinning reader does millions
        assert!(n <= 20, "{n} reads in 200 ms at EOF");
    }

    /// A TCP client finds its server, frames cross both ways in pieces,
    /// and after the server's side drops the client connects again.
    #[tokio::test]
    async fn tcp_links_connect_carry_frames_and_reconnect() {
        use mavlink::dialects::common::HEARTBEAT_DATA;
        let (stx, mut srx) = mpsc::channel(16);
        let server = Link::open(0, &Address::TcpIn("127.0.0.1:0".into()), stx).await.unwrap();
        let port = server.local_addr().unwrap().port();
        let (ctx, mut crx) = mpsc::channel(16);
        let client = Link::open(1, &Address::Tcp(format!("127.0.0.1:{port}")), ctx).await.unwrap();
        let h = MavHeader { system_id: 7, component_id: 1, sequence: 0 };
        let hb = crate::wire::encode(h, &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
        // the client sends as soon as it is connected
        let got = loop {
            client.send(None, &hb).await;
            if let Ok(Some(i)) = tokio::time::timeout(Duration::from_millis(50), srx.recv()).await {
                break i;
            }
        };
        assert_eq!(got.header.system_id, 7);
        assert!(matches!(got.peer, Peer::Tcp(1)));
        server.send(Some(got.peer), &hb).await;
        let back = tokio::time::timeout(Duration::from_secs(5), crx.recv()).await.unwrap().unwrap();
        assert_eq!(back.header.system_id, 7);
        // the server drops the connection (its peer's socket shut): the client reconnects as connection 2
        if let Kind::Tcp { conns, .. } = &server.kind {
            let s = conns.lock().unwrap()[0].1.clone();
            let fd = std::os::fd::AsRawFd::as_raw_fd(&*s);
            // SAFETY: shutting down a socket we own; the fd stays valid
            unsafe { libc_shutdown(fd) };
        }
        let again = loop {
            client.send(None, &hb).await;
            if let Ok(Some(i)) = tokio::time::timeout(Duration::from_millis(50), srx.recv()).await {
                if i.peer == Peer::Tcp(2) {
                    break i;
                }
            }
        };
        assert_eq!(again.header.system_id, 7);
    }

    extern "C" {
        fn shutdown(fd: i32, how: i32) -> i32;
    }

    unsafe fn libc_shutdown(fd: i32) {
        shutdown(fd, 2);
    }

    #[test]
    fn silent_peers_age_out_and_the_table_is_bounded() {
        let t0 = Instant::now();
        let addr = |p: u16| SocketAddr::from(([127, 0, 0, 1], p));
        let mut peers = Peers::default();
        peers.seen(addr(1), t0);
        peers.seen(addr(2), t0 + Duration::from_secs(5));
        let t = PEER_TIMEOUT.as_secs();
        assert_eq!(peers.live(t0 + Duration::from_secs(t - 1)).len(), 2);
        // peer 1 silent for longer than the timeout: gone; peer 2 (5 s later) stays
        assert_eq!(peers.live(t0 + Duration::from_secs(t + 1)), vec![addr(2)]);
        // it comes back when it sends again
        peers.seen(addr(1), t0 + Duration::from_secs(t + 2));
        assert_eq!(peers.live(t0 + Duration::from_secs(t + 2)).len(), 2);
        // at most MAX_PEERS: the one heard from longest ago goes first
        for p in 10..10 + MAX_PEERS as u16 {
            peers.seen(addr(p), t0 + Duration::from_secs(t + 3));
        }
        let live = peers.live(t0 + Duration::from_secs(t + 3));
        assert_eq!(live.len(), MAX_PEERS);
        assert!(!live.contains(&addr(2)) && !live.contains(&addr(1)));
    }
}
