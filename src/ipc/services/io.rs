//! The thin send/receive/event helpers on the ports: copy or loan and send, take the latest
//! or every sample, refresh connections, notify and wait.

use core::fmt::Debug;
use core::time::Duration;

use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::{Notifier, NotifierNotifyError};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::{ConnectionFailure, UpdateConnections};
use iceoryx2::port::{LoanError, ReceiveError as IoxReceiveError, SendError as IoxSendError};
use iceoryx2::prelude::ZeroCopySend;
use iceoryx2::service::Service;

/// Why [`send_copy`] failed.
#[derive(Debug, thiserror::Error)]
pub enum SendError {
    /// No sample could be loaned (all loaned: a previous sample is still held).
    #[error("cannot loan a sample: {0}")]
    Loan(#[source] LoanError),
    /// The sample could not be delivered.
    #[error("cannot send: {0}")]
    Send(#[source] IoxSendError),
}

/// Copies `value` into a loaned sample and sends it; returns how many subscribers it reached
/// (0 when none is connected, which is not an error). Never blocks with safe overflow on.
/// Allocates one small heap block per call in iceoryx2 0.10 (the loan's shared state).
pub fn send_copy<S, T>(publisher: &Publisher<S, T, ()>, value: &T) -> Result<usize, SendError>
where
    S: Service,
    T: Debug + ZeroCopySend + Copy + 'static,
{
    let sample = publisher.loan_uninit().map_err(SendError::Loan)?;
    sample.write_payload(*value).send().map_err(SendError::Send)
}

/// A sample loaned ahead of time and already holding a value, to be overwritten and sent
/// later ([`loan`], [`send_loaned`]).
pub type Loaned<S, T> = iceoryx2::sample_mut::SampleMut<S, T, ()>;

/// Loans a sample now and writes `value` into it, so that a later [`send_loaned`] only
/// overwrites and publishes: the loan (and iceoryx2 0.10's one small allocation per loan)
/// moves out of the time-critical part of a cycle, and the sample's memory is already mapped
/// and written once. Holds one of the publisher's `max_loaned_samples` until sent or dropped.
pub fn loan<S, T>(publisher: &Publisher<S, T, ()>, value: &T) -> Result<Loaned<S, T>, SendError>
where
    S: Service,
    T: Debug + ZeroCopySend + Copy + 'static,
{
    Ok(publisher
        .loan_uninit()
        .map_err(SendError::Loan)?
        .write_payload(*value))
}

/// Overwrites a sample from [`loan`] with `value` and sends it; returns how many subscribers
/// it reached.
pub fn send_loaned<S, T>(mut sample: Loaned<S, T>, value: &T) -> Result<usize, SendError>
where
    S: Service,
    T: Debug + ZeroCopySend + Copy + 'static,
{
    *sample.payload_mut() = *value;
    sample.send().map_err(SendError::Send)
}

/// Why a subscriber could not receive.
#[derive(Debug, thiserror::Error)]
pub enum ReceiveError {
    /// iceoryx2 could not receive (connection to a publisher failed, or too many borrows).
    #[error("cannot receive: {0}")]
    Receive(#[from] IoxReceiveError),
}

/// Drains the subscriber's queue and returns a copy of the newest frame, `None` when nothing
/// new arrived. Every sample is released before returning. Takes at most `buffer_size`
/// samples per call, so it is bounded even against a fast publisher.
pub fn receive_latest<S, T>(subscriber: &Subscriber<S, T, ()>) -> Result<Option<T>, ReceiveError>
where
    S: Service,
    T: Debug + ZeroCopySend + Copy + 'static,
{
    let mut latest = None;
    for _ in 0..subscriber.buffer_size().max(1) {
        match subscriber.receive()? {
            Some(sample) => latest = Some(*sample.payload()),
            None => break,
        }
    }
    Ok(latest)
}

/// Hands every queued frame, oldest first, to `f` and releases it; returns how many. Takes at
/// most `buffer_size` samples per call.
pub fn receive_each<S, T, F>(
    subscriber: &Subscriber<S, T, ()>,
    mut f: F,
) -> Result<usize, ReceiveError>
where
    S: Service,
    T: Debug + ZeroCopySend + 'static,
    F: FnMut(&T),
{
    let mut n = 0;
    for _ in 0..subscriber.buffer_size().max(1) {
        match subscriber.receive()? {
            Some(sample) => {
                f(sample.payload());
                n += 1;
            }
            None => break,
        }
    }
    Ok(n)
}

/// Why [`update_connections`] failed.
#[derive(Debug, thiserror::Error)]
pub enum UpdateConnectionsError {
    /// A connection to a subscriber could not be established.
    #[error("cannot update connections: {0}")]
    Connection(#[from] ConnectionFailure),
}

/// Sets up the connections to peers that attached since the port's last send, receive or
/// notify, now: a publisher connects new subscribers and delivers their history, a subscriber
/// maps new publishers' data segments, a notifier connects new listeners. iceoryx2 has no
/// background thread and otherwise does this inside the next hot-path call, with heap
/// allocations and tens of µs (`tests/ipc_alloc.rs`). Call it on every port once the peers
/// are up, before the real-time loop; and on a waiting publisher (lockstep) so a late
/// controller still gets the pending frame.
pub fn update_connections<P: UpdateConnections>(port: &P) -> Result<(), UpdateConnectionsError> {
    Ok(port.update_connections()?)
}

/// Why [`notify`] failed.
#[derive(Debug, thiserror::Error)]
pub enum NotifyError {
    /// iceoryx2 could not notify.
    #[error("cannot notify: {0}")]
    Notify(#[from] NotifierNotifyError),
}

/// Wakes every listener of the notifier's service; returns how many were notified.
pub fn notify<S: Service>(notifier: &Notifier<S>) -> Result<usize, NotifyError> {
    Ok(notifier.notify()?)
}

/// Why waiting on a listener failed.
#[derive(Debug, thiserror::Error)]
pub enum WaitError {
    /// A signal interrupted the wait; check the shutdown flag and wait again.
    #[error("wait interrupted by a signal")]
    Interrupted,
    /// iceoryx2 could not wait.
    #[error("cannot wait for events: {0}")]
    Wait(#[source] ListenerWaitError),
}

impl From<ListenerWaitError> for WaitError {
    fn from(e: ListenerWaitError) -> Self {
        match e {
            ListenerWaitError::InterruptSignal => WaitError::Interrupted,
            e => WaitError::Wait(e),
        }
    }
}

/// Consumes every pending notification without blocking; returns how many there were.
pub fn drain_events<S: Service>(listener: &Listener<S>) -> Result<u64, WaitError> {
    Ok(listener.try_wait(|_| {})?)
}

/// Waits up to `timeout` for a notification, then consumes every pending one; returns how many
/// (0 on timeout). A relative, millisecond-scale wait: not a clock.
pub fn wait_events<S: Service>(
    listener: &Listener<S>,
    timeout: Duration,
) -> Result<u64, WaitError> {
    Ok(listener.timed_wait(|_| {}, timeout)?)
}
