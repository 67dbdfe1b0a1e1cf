//! Decimation of one channel to at most one message per window of the message time.
//!
//! The time axis of a channel is cut into windows of `period` \[ns\] (window `w` holds the
//! log times `w·period ≤ t < (w+1)·period`). Of each window the newest message is kept and
//! sent when the window is over: when a message of another window is offered, or, if none
//! comes (the end of a burst, a paused run), at the second [`Decimator::tick`] that finds it
//! still held. A message that arrives for a window already sent by a tick is dropped, so a
//! window never yields two messages: the count a client receives is the number of windows
//! the published times touch, whatever the wall clock did meanwhile.
//!
//! Windows are of message time (not wall time) so that a burst of recorded or lagging frames
//! is thinned the same way as a live stream and a test can count exactly. Pure: no clock.

/// A message that leaves the decimator: its log time \[ns\] and its bytes.
pub type Released = (u64, Vec<u8>);

/// The state of one channel.
#[derive(Debug)]
pub struct Decimator {
    period_ns: u64,
    held: Option<Held>,
    /// The window a tick released last (a later message of it is dropped).
    ticked: Option<u64>,
}

#[derive(Debug)]
struct Held {
    window: u64,
    t_ns: u64,
    data: Vec<u8>,
    /// Ticks that found this message held.
    ticks: u8,
}

/// What [`Decimator::offer`] did.
#[derive(Debug, Default, PartialEq, Eq)]
pub struct Offered {
    /// The newest message of the window that just ended, to send now.
    pub release: Option<Released>,
    /// A message was thrown away (the held one replaced, or the offered one dropped).
    pub discarded: bool,
}

impl Decimator {
    /// A decimator of windows `period_ns` \[ns\] long (at least 1).
    pub fn new(period_ns: u64) -> Self {
        Self {
            period_ns: period_ns.max(1),
            held: None,
            ticked: None,
        }
    }

    /// A message at log time `t_ns` \[ns\].
    pub fn offer(&mut self, t_ns: u64, data: &[u8]) -> Offered {
        let window = t_ns / self.period_ns;
        let mut out = Offered::default();
        if self.held.as_ref().is_some_and(|h| h.window != window) {
            out.release = self.held.take().map(|h| (h.t_ns, h.data));
        }
        if self.ticked == Some(window) {
            out.discarded = true;
            return out;
        }
        match &mut self.held {
            Some(h) => {
                // Same window: the newer message replaces the held one.
                h.t_ns = t_ns;
                h.data.clear();
                h.data.extend_from_slice(data);
                h.ticks = 0;
                out.discarded = true;
            }
            None => {
                self.held = Some(Held {
                    window,
                    t_ns,
                    data: data.to_vec(),
                    ticks: 0,
                });
            }
        }
        out
    }

    /// A beat of the server (about once per period): a message held since the previous beat
    /// is released, and its window closed.
    pub fn tick(&mut self) -> Option<Released> {
        let h = self.held.as_mut()?;
        if h.ticks == 0 {
            h.ticks = 1;
            return None;
        }
        let h = self.held.take()?;
        self.ticked = Some(h.window);
        Some((h.t_ns, h.data))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Offers `times` (payload = the time as text), then ticks twice; what came out.
    fn run(d: &mut Decimator, times: &[u64]) -> Vec<u64> {
        let mut out = Vec::new();
        for &t in times {
            if let Some((rt, data)) = d.offer(t, t.to_string().as_bytes()).release {
                assert_eq!(data, rt.to_string().as_bytes());
                out.push(rt);
            }
        }
        for _ in 0..2 {
            out.extend(d.tick().map(|(t, _)| t));
        }
        out
    }

    #[test]
    fn the_newest_of_each_window_leaves() {
        let mut d = Decimator::new(10);
        let times: Vec<u64> = (0..100).collect();
        assert_eq!(run(&mut d, &times), [9, 19, 29, 39, 49, 59, 69, 79, 89, 99]);
        // A gap of empty windows yields nothing for them.
        assert_eq!(run(&mut d, &[1000, 1005, 5003]), [1005, 5003]);
    }

    #[test]
    fn a_tick_closes_its_window_for_good() {
        let mut d = Decimator::new(10);
        assert_eq!(d.offer(3, b"a").release, None);
        assert_eq!(d.tick(), None, "held for less than a beat");
        assert_eq!(d.tick(), Some((3, b"a".to_vec())));
        let late = d.offer(7, b"b");
        assert!(late.discarded && late.release.is_none());
        assert_eq!(d.tick(), None);
        assert_eq!(d.tick(), None, "the late message of a sent window is gone");
        // The next window starts afresh.
        assert_eq!(d.offer(12, b"c"), Offered::default());
        assert_eq!(d.offer(25, b"d").release, Some((12, b"c".to_vec())));
    }

    #[test]
    fn a_fresh_message_resets_the_beat() {
        let mut d = Decimator::new(10);
        d.offer(1, b"a");
        assert_eq!(d.tick(), None);
        assert!(d.offer(2, b"b").discarded);
        assert_eq!(d.tick(), None, "b arrived after the first beat");
        assert_eq!(d.tick(), Some((2, b"b".to_vec())));
    }
}
