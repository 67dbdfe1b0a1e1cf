//! Commands that start other ehactl processes and collect their outputs: the demo
//! ([`demo`](mod@demo), controller + simulated plant), the soak ([`soak`]), the latency benchmark's
//! rounds ([`bench`](mod@bench)) and the UDP chain ([`udp_chain`], controller + bridge + fake driver).
//! How their children are started and stopped, and the verdict on a run, are in
//! [`children`]. Nothing here runs on a real-time path.

pub mod bench;
pub mod children;
pub mod demo;
pub mod scale;
pub mod soak;
pub mod udp_chain;

/// An iceoryx2 service prefix no other run uses: `{base}-{kind}-{pid}-{ns}`, so parallel
/// runs never meet.
pub fn unique_prefix(base: &str, kind: &str) -> String {
    let ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0)
        % 1_000_000_000;
    format!("{base}-{kind}-{}-{ns}", std::process::id())
}
