//! A one-slot handoff of boxed values between a non-real-time thread (the producer) and the
//! real-time thread (the consumer), without a lock, an allocation or a free on the consumer's
//! side (docs/parameters.md).
//!
//! The producer allocates a `Box<T>` and [`offer`](Handoff::offer)s it; the consumer
//! [`take`](Handoff::take)s it at a cycle boundary (one atomic swap), uses it, and
//! [`give_back`](Handoff::give_back)s it (one atomic swap), so the producer
//! [`reclaim`](Handoff::reclaim)s it and frees it on its own thread. Besides, the consumer can
//! [`report`](Handoff::report) three numbers once (the first sample computed with a change),
//! which the producer reads with [`Handoff::reported`].
//!
//! Protocol: one box in flight at a time — the producer offers the next only after reclaiming
//! the last. A violation never frees on the consumer's side: a box given back over one not yet
//! reclaimed is leaked instead.

use std::sync::atomic::{AtomicPtr, AtomicU64, Ordering};

/// The handoff slot (share it in an `Arc`).
pub struct Handoff<T> {
    inbox: AtomicPtr<T>,
    outbox: AtomicPtr<T>,
    report_tag: AtomicU64,
    report_a: AtomicU64,
    report_b: AtomicU64,
}

// SAFETY: the slot owns at most two `Box<T>`s through raw pointers; each is moved between
// threads whole by an atomic swap (acquire/release), never aliased, so the slot is `Send`
// and `Sync` whenever `T` is `Send`.
#[allow(unsafe_code)]
unsafe impl<T: Send> Send for Handoff<T> {}
// SAFETY: as above: every access to a box goes through an atomic swap that hands it to
// exactly one thread.
#[allow(unsafe_code)]
unsafe impl<T: Send> Sync for Handoff<T> {}

impl<T> Default for Handoff<T> {
    fn default() -> Self {
        Self::new()
    }
}

/// `b` as a raw pointer (owned by whoever holds the pointer next).
fn raw<T>(b: Box<T>) -> *mut T {
    Box::into_raw(b)
}

/// The box behind `p`, if any.
///
/// `p` must be null or come from [`raw`] and not have been turned back into a box since.
#[allow(unsafe_code)]
fn unraw<T>(p: *mut T) -> Option<Box<T>> {
    if p.is_null() {
        None
    } else {
        // SAFETY: every non-null pointer in the slot came from `Box::into_raw` and was moved
        // out of the slot by a swap, so this is its only owner.
        Some(unsafe { Box::from_raw(p) })
    }
}

impl<T> Handoff<T> {
    /// An empty slot.
    pub const fn new() -> Self {
        Self {
            inbox: AtomicPtr::new(std::ptr::null_mut()),
            outbox: AtomicPtr::new(std::ptr::null_mut()),
            report_tag: AtomicU64::new(0),
            report_a: AtomicU64::new(0),
            report_b: AtomicU64::new(0),
        }
    }

    /// Producer: offer `b`; given back if a box is still waiting to be taken.
    pub fn offer(&self, b: Box<T>) -> Result<(), Box<T>> {
        let p = raw(b);
        match self.inbox.compare_exchange(
            std::ptr::null_mut(),
            p,
            Ordering::AcqRel,
            Ordering::Acquire,
        ) {
            Ok(_) => Ok(()),
            Err(_) => Err(unraw(p).expect("the pointer just made")),
        }
    }

    /// Producer: take back the offered box if the consumer has not taken it yet.
    pub fn withdraw(&self) -> Option<Box<T>> {
        unraw(self.inbox.swap(std::ptr::null_mut(), Ordering::AcqRel))
    }

    /// Producer: the box the consumer gave back, if any (free it here).
    pub fn reclaim(&self) -> Option<Box<T>> {
        unraw(self.outbox.swap(std::ptr::null_mut(), Ordering::AcqRel))
    }

    /// Producer: the last report, `(tag, a, b)` (tag 0: none yet).
    pub fn reported(&self) -> (u64, u64, u64) {
        let tag = self.report_tag.load(Ordering::Acquire);
        (
            tag,
            self.report_a.load(Ordering::Relaxed),
            self.report_b.load(Ordering::Relaxed),
        )
    }

    /// Consumer: the offered box, if any. One atomic swap; no allocation. Real-time path.
    #[inline]
    pub fn take(&self) -> Option<Box<T>> {
        if self.inbox.load(Ordering::Relaxed).is_null() {
            return None;
        }
        unraw(self.inbox.swap(std::ptr::null_mut(), Ordering::AcqRel))
    }

    /// Consumer: hand `b` back for the producer to free. One atomic swap; never frees here
    /// (a box not yet reclaimed is leaked, see the module docs). Real-time path.
    #[inline]
    pub fn give_back(&self, b: Box<T>) {
        let old = self.outbox.swap(raw(b), Ordering::AcqRel);
        // A protocol violation: leak rather than free on the real-time thread.
        std::mem::forget(unraw(old));
    }

    /// Consumer: report `(tag ≠ 0, a, b)`; `a` and `b` are written before `tag`, so a reader
    /// that sees `tag` sees them. Real-time path.
    #[inline]
    pub fn report(&self, tag: u64, a: u64, b: u64) {
        self.report_a.store(a, Ordering::Relaxed);
        self.report_b.store(b, Ordering::Relaxed);
        self.report_tag.store(tag, Ordering::Release);
    }
}

impl<T> Drop for Handoff<T> {
    fn drop(&mut self) {
        drop(self.withdraw());
        drop(self.reclaim());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    #[test]
    fn one_box_goes_round() {
        let h = Handoff::new();
        assert!(h.take().is_none());
        h.offer(Box::new(7u64)).unwrap();
        assert_eq!(*h.offer(Box::new(8)).unwrap_err(), 8, "one at a time");
        let mut b = h.take().unwrap();
        *b += 1;
        h.give_back(b);
        assert!(h.take().is_none());
        assert_eq!(*h.reclaim().unwrap(), 8);
        assert!(h.reclaim().is_none());
        h.offer(Box::new(1)).unwrap();
        assert_eq!(*h.withdraw().unwrap(), 1);
        assert!(h.take().is_none());
    }

    #[test]
    fn many_boxes_between_two_threads() {
        let h = Arc::new(Handoff::<u64>::new());
        let c = Arc::clone(&h);
        let n = 10_000u64;
        let consumer = std::thread::spawn(move || {
            let mut sum = 0;
            let mut got = 0;
            while got < n {
                if let Some(b) = c.take() {
                    sum += *b;
                    got += 1;
                    c.report(got, *b, 0);
                    c.give_back(b);
                }
                std::hint::spin_loop();
            }
            sum
        });
        let mut next = 0;
        while next < n {
            if let Some(b) = h.reclaim() {
                drop(b);
            }
            let (tag, a, _) = h.reported();
            if tag == next {
                h.offer(Box::new(next + 1)).unwrap();
                next += 1;
                while h.reported().0 < next {
                    std::hint::spin_loop();
                }
                assert_eq!(h.reported().1, next);
                let _ = a;
            }
        }
        assert_eq!(consumer.join().unwrap(), n * (n + 1) / 2);
    }
}
