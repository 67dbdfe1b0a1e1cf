//! Two network namespaces joined by a veth pair, for the tests that cross a real network
//! (the UDP bridge's chain, the lab network's fleet view). Root and iproute2 only.

use std::process::Command;

/// Run `ip args…`; its stderr on failure.
pub fn ip(args: &[&str]) -> Result<(), String> {
    let o = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| e.to_string())?;
    if o.status.success() {
        Ok(())
    } else {
        Err(format!(
            "ip {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&o.stderr).trim()
        ))
    }
}

/// Why the namespaces cannot be made here (not root, no `ip`), or `None`.
pub fn netns_unavailable() -> Option<String> {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let root = status
        .lines()
        .find_map(|l| l.strip_prefix("Uid:"))
        .and_then(|l| l.split_whitespace().nth(1))
        == Some("0");
    if !root {
        return Some("not root".into());
    }
    match Command::new("ip").arg("-V").output() {
        Ok(o) if o.status.success() => None,
        _ => Some("the `ip` command (iproute2) is missing".into()),
    }
}

/// Two network namespaces joined by a veth pair, removed on drop.
pub struct NetnsPair {
    /// The first namespace's name.
    pub a: String,
    /// The second's.
    pub b: String,
    /// The veth end in `a`.
    pub dev_a: String,
}

impl NetnsPair {
    /// Namespaces named after `tag` and this process; `a` holds `10.<subnet>.0.1/24` on its
    /// end, `b` `10.<subnet>.0.2/24`.
    pub fn create(tag: &str, subnet: u8) -> Result<Self, String> {
        let id = std::process::id() % 100_000;
        let pair = Self {
            a: format!("eh{tag}{id}a"),
            b: format!("eh{tag}{id}b"),
            dev_a: format!("eh{tag}{id}x"),
        };
        let vb = format!("eh{tag}{id}y");
        ip(&["netns", "add", &pair.a])?;
        ip(&["netns", "add", &pair.b])?;
        ip(&[
            "link",
            "add",
            &pair.dev_a,
            "netns",
            &pair.a,
            "type",
            "veth",
            "peer",
            "name",
            &vb,
            "netns",
            &pair.b,
        ])?;
        for (ns, dev, host) in [(&pair.a, &pair.dev_a, 1), (&pair.b, &vb, 2)] {
            let addr = format!("10.{subnet}.0.{host}/24");
            ip(&["-n", ns, "addr", "add", &addr, "dev", dev])?;
            ip(&["-n", ns, "link", "set", dev, "up"])?;
            ip(&["-n", ns, "link", "set", "lo", "up"])?;
        }
        Ok(pair)
    }

    /// Set `a`'s end of the link up or down.
    pub fn link(&self, up: bool) {
        let state = if up { "up" } else { "down" };
        ip(&["-n", &self.a, "link", "set", &self.dev_a, state]).unwrap();
    }

    /// Bytes `a`'s end has sent.
    pub fn tx_bytes(&self) -> u64 {
        let o = Command::new("ip")
            .args(["netns", "exec", &self.a, "cat"])
            .arg(format!("/sys/class/net/{}/statistics/tx_bytes", self.dev_a))
            .output()
            .unwrap();
        String::from_utf8_lossy(&o.stdout)
            .trim()
            .parse()
            .unwrap_or(0)
    }
}

impl Drop for NetnsPair {
    fn drop(&mut self) {
        let _ = ip(&["netns", "del", &self.a]);
        let _ = ip(&["netns", "del", &self.b]);
    }
}
