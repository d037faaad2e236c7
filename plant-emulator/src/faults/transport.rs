//! `FaultyTransport`: any [`CanTransport`] with the plan's transport faults applied to what is
//! sent through it (received frames pass unchanged; their Syncs set the fault windows' cycle).

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::Instant;

use can_protocol::transport::TransportCounters;
use can_protocol::{CanFrame, CanTransport, Received, TransportError};

use super::inject::{FaultInjector, FaultStats, Verdict};
use super::plan::FaultPlan;

/// Delayed frames held at most; beyond this the oldest is sent at once (a plan with a huge
/// delay at a high rate must not grow the queue without bound).
const MAX_DELAYED: usize = 4096;

/// A transport that loses, delays and corrupts the frames sent through it as a
/// [`FaultPlan`] says. Delayed frames leave from `send` or `recv`, whichever runs after their
/// release time: the emulator is always in one of the two.
#[derive(Debug)]
pub struct FaultyTransport<T> {
    inner: T,
    injector: FaultInjector,
    delayed: VecDeque<(Instant, CanFrame)>,
}

impl<T: CanTransport> FaultyTransport<T> {
    pub fn new(inner: T, plan: FaultPlan) -> Self {
        Self {
            inner,
            injector: FaultInjector::new(plan),
            delayed: VecDeque::with_capacity(64),
        }
    }

    pub fn inner(&self) -> &T {
        &self.inner
    }

    pub fn into_inner(self) -> T {
        self.inner
    }

    pub fn stats(&self) -> FaultStats {
        self.injector.stats()
    }

    /// Sets the cycle the fault windows are judged against (the CANopen profiles count SYNCs
    /// themselves: a SYNC carries no cycle number).
    pub fn set_cycle(&mut self, cycle: u64) {
        self.injector.set_cycle(cycle);
    }

    /// Frames waiting for their release time.
    pub fn pending(&self) -> usize {
        self.delayed.len()
    }

    async fn release_due(&mut self, now: Instant) -> Result<(), TransportError> {
        while let Some(&(at, frame)) = self.delayed.front() {
            if at > now && self.delayed.len() <= MAX_DELAYED {
                break;
            }
            self.delayed.pop_front();
            self.inner.send(&frame).await?;
        }
        Ok(())
    }
}

impl<T: CanTransport + Send> CanTransport for FaultyTransport<T> {
    async fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        let now = Instant::now();
        self.release_due(now).await?;
        match self.injector.on_send(frame, now) {
            Verdict::Send(f) => {
                self.inner.send(&f).await?;
                match self.injector.foreign_after(&f) {
                    Some(other) => self.inner.send(&other).await,
                    None => Ok(()),
                }
            }
            Verdict::Delay { frame, at } => {
                self.delayed.push_back((at, frame));
                self.release_due(now).await
            }
            Verdict::Drop => Ok(()),
        }
    }

    async fn recv(&mut self) -> Result<Received, TransportError> {
        loop {
            self.release_due(Instant::now()).await?;
            let next = self.delayed.front().map(|&(at, _)| at);
            let received = match next {
                Some(at) => {
                    tokio::select! {
                        r = self.inner.recv() => Some(r),
                        _ = tokio::time::sleep_until(at.into()) => None,
                    }
                }
                None => Some(self.inner.recv().await),
            };
            if let Some(r) = received {
                if let Ok(Received::Frame { frame, .. }) = &r {
                    self.injector.observe_received(frame);
                }
                return r;
            }
        }
    }

    fn counters(&self) -> Arc<TransportCounters> {
        self.inner.counters()
    }

    fn has_bit_timing(&self) -> bool {
        self.inner.has_bit_timing()
    }
}
