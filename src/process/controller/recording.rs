//! What the controller knows of the recorder, from its acknowledgements — pure, no clock (the
//! instants come in as arguments).
//!
//! The controller publishes one [`JournalFrame`](crate::wire::JournalFrame) per loop step;
//! the recorder answers with [`RecorderAck`]s saying how far it has taken the journal and how
//! deep its queue is. From them:
//!
//! * **lockstep** may wait: before a frame that would overwrite one the recorder has not taken
//!   ([`RecorderLink::must_wait`]), the shell polls the acknowledgements, at most
//!   `record.wait_s`; then the recorder is [`Lost`](RecorderState::Lost) and the run goes on
//!   without waiting (until it acknowledges again);
//! * **timer and triggered** never wait: a frame published a whole queue ahead of the last
//!   acknowledgement is counted in [`RecorderLink::dropped`] and the state is
//!   [`Behind`](RecorderState::Behind); no acknowledgement for `record.lost_after_s` while
//!   frames are outstanding makes it `Lost`.
//!
//! A recorder that reports it cannot write is [`Failed`](RecorderState::Failed) (it still
//! takes frames, so waiting for it costs nothing). Before the first acknowledgement there is
//! no recorder as far as the controller knows ([`RecorderState::None`]): nothing waits, nothing
//! is counted.

use crate::wire::{NO_JOURNAL, RecorderAck, RecorderState};

/// Queue slots a lockstep controller keeps free: the plant's truth frame of a sample can be
/// published before the recorder has seen the journal frame of the same sample, so the
/// plant's queue runs up to two frames ahead of the journal's.
pub const SPARE_SLOTS: u64 = 4;

/// The controller's view of the recorder.
#[derive(Clone, Copy, Debug)]
pub struct RecorderLink {
    state: RecorderState,
    /// Newest journal `seq` the recorder has taken (`None`: none yet).
    acked: Option<u64>,
    /// The recorder's queue \[frames\].
    queue: u64,
    /// Last `ack_seq` seen, to tell a fresh acknowledgement from the history sample.
    ack_seq: Option<u64>,
    /// When the recorder last made progress (or first appeared) \[ns\].
    progress_ns: u64,
    /// Newest journal `seq` published.
    published: Option<u64>,
    /// Journal frames published that the recorder may not get.
    dropped: u64,
    /// Lockstep waits that ran out.
    waits_given_up: u64,
    /// The recorder's own gap count (its last acknowledgement).
    gaps: u64,
    /// The timer-mode loss timeout \[ns\].
    lost_after_ns: u64,
}

impl RecorderLink {
    /// No recorder seen yet; `lost_after_ns` is `record.lost_after_s`. Not real-time.
    pub fn new(lost_after_ns: u64) -> Self {
        Self {
            state: RecorderState::None,
            acked: None,
            queue: 0,
            ack_seq: None,
            progress_ns: 0,
            published: None,
            dropped: 0,
            waits_given_up: 0,
            gaps: 0,
            lost_after_ns,
        }
    }

    /// The state now.
    pub fn state(&self) -> RecorderState {
        self.state
    }

    /// Journal frames published that the recording may lack.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Lockstep waits that ran out.
    pub fn waits_given_up(&self) -> u64 {
        self.waits_given_up
    }

    /// The recorder's own count of missing journal frames, as last acknowledged.
    pub fn gaps(&self) -> u64 {
        self.gaps
    }

    /// An acknowledgement taken at `now_ns`. Real-time path.
    pub fn on_ack(&mut self, a: &RecorderAck, now_ns: u64) {
        if self.ack_seq == Some(a.ack_seq) {
            return;
        }
        self.ack_seq = Some(a.ack_seq);
        self.queue = a.queue_frames.max(1);
        self.gaps = a.gaps;
        let acked = (a.seq != NO_JOURNAL).then_some(a.seq);
        if self.state == RecorderState::None || acked != self.acked {
            self.progress_ns = now_ns;
        }
        self.acked = acked;
        self.state = if a.state == RecorderState::Failed as u32 {
            RecorderState::Failed
        } else if self.unread_after(self.published) > self.queue {
            RecorderState::Behind
        } else {
            RecorderState::Recording
        };
    }

    /// Frames the recorder would have unread once `seq` is published.
    fn unread_after(&self, seq: Option<u64>) -> u64 {
        let Some(s) = seq else { return 0 };
        match self.acked {
            Some(a) => s.saturating_sub(a),
            None => s.saturating_add(1),
        }
    }

    /// Lockstep: whether publishing `seq` now would leave fewer than [`SPARE_SLOTS`] free in
    /// the recorder's queues. Real-time path.
    pub fn must_wait(&self, seq: u64) -> bool {
        matches!(
            self.state,
            RecorderState::Recording | RecorderState::Behind | RecorderState::Failed
        ) && self.unread_after(Some(seq)) + SPARE_SLOTS > self.queue
    }

    /// Lockstep: the wait for the recorder ran out; it is lost until it acknowledges
    /// progress again. Real-time path.
    pub fn give_up(&mut self) {
        self.waits_given_up += 1;
        self.state = RecorderState::Lost;
    }

    /// Journal frame `seq` went out at `now_ns`: count it if the recorder may not get it, and
    /// call the recorder lost after `lost_after_ns` without progress. Real-time path.
    pub fn on_publish(&mut self, seq: u64, now_ns: u64) {
        self.published = Some(seq);
        if self.state == RecorderState::None {
            return;
        }
        let outstanding = self.unread_after(Some(seq)) > 0;
        if outstanding && now_ns.saturating_sub(self.progress_ns) > self.lost_after_ns {
            self.state = RecorderState::Lost;
        }
        match self.state {
            RecorderState::Lost => self.dropped += 1,
            _ if self.unread_after(Some(seq)) > self.queue => {
                self.dropped += 1;
                if self.state != RecorderState::Failed {
                    self.state = RecorderState::Behind;
                }
            }
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ack(seq: u64, n: u64, queue: u64) -> RecorderAck {
        RecorderAck {
            seq,
            ack_seq: n,
            queue_frames: queue,
            ..RecorderAck::zeroed()
        }
    }

    #[test]
    fn without_a_recorder_nothing_waits_and_nothing_is_counted() {
        let mut l = RecorderLink::new(1_000);
        for s in 0..100 {
            assert!(!l.must_wait(s));
            l.on_publish(s, s * 1_000_000);
        }
        assert_eq!((l.state(), l.dropped()), (RecorderState::None, 0));
    }

    #[test]
    fn lockstep_waits_a_queue_ahead_and_gives_up_once() {
        let mut l = RecorderLink::new(u64::MAX);
        l.on_ack(&ack(NO_JOURNAL, 0, 8), 0);
        assert_eq!(l.state(), RecorderState::Recording);
        for s in 0..4 {
            assert!(!l.must_wait(s), "{s}");
            l.on_publish(s, 0);
        }
        assert!(l.must_wait(4), "the 5th frame would leave fewer than SPARE_SLOTS free");
        l.on_ack(&ack(1, 1, 8), 10);
        assert!(!l.must_wait(4) && !l.must_wait(5) && l.must_wait(6));
        l.give_up();
        assert!(!l.must_wait(6), "lost: the run goes on");
        for s in 4..=10 {
            l.on_publish(s, 20);
        }
        assert_eq!((l.dropped(), l.waits_given_up()), (7, 1));
        l.on_ack(&ack(10, 2, 8), 30);
        assert_eq!(l.state(), RecorderState::Recording, "progress: found again");
    }

    #[test]
    fn timer_mode_counts_what_overflows_and_calls_a_silent_recorder_lost() {
        let mut l = RecorderLink::new(1_000);
        l.on_ack(&ack(NO_JOURNAL, 0, 2), 0);
        l.on_publish(0, 10);
        l.on_publish(1, 20);
        assert_eq!((l.state(), l.dropped()), (RecorderState::Recording, 0));
        l.on_publish(2, 30);
        assert_eq!((l.state(), l.dropped()), (RecorderState::Behind, 1));
        l.on_ack(&ack(2, 1, 2), 40);
        assert_eq!(l.state(), RecorderState::Recording);
        l.on_publish(3, 500);
        l.on_publish(4, 2_000);
        assert_eq!(l.state(), RecorderState::Lost, "no progress for > 1 µs");
        assert_eq!(l.dropped(), 2);
        let failed = RecorderAck {
            state: RecorderState::Failed as u32,
            ..ack(4, 2, 2)
        };
        l.on_ack(&failed, 2_100);
        assert_eq!(l.state(), RecorderState::Failed);
    }
}
