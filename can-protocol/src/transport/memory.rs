//! An in-process transport pair over tokio channels, for tests that run bench and valve in one
//! process without sockets. Frames keep their order; nothing is lost; no bit timing.

use super::{realtime_ns, CanTransport, Received, TransportCounters, TransportError};
use crate::frame::CanFrame;
use std::io;
use std::sync::Arc;
use tokio::sync::mpsc;

/// One end of an in-process link.
#[derive(Debug)]
pub struct MemoryTransport {
    tx: mpsc::UnboundedSender<CanFrame>,
    rx: mpsc::UnboundedReceiver<CanFrame>,
    counters: Arc<TransportCounters>,
}

impl MemoryTransport {
    /// Two connected ends: what one sends, the other receives.
    pub fn pair() -> (Self, Self) {
        let (a_tx, b_rx) = mpsc::unbounded_channel();
        let (b_tx, a_rx) = mpsc::unbounded_channel();
        let end = |tx, rx| Self {
            tx,
            rx,
            counters: Arc::default(),
        };
        (end(a_tx, a_rx), end(b_tx, b_rx))
    }
}

fn peer_gone() -> io::Error {
    io::Error::new(
        io::ErrorKind::BrokenPipe,
        "the other end of the memory link is gone",
    )
}

impl CanTransport for MemoryTransport {
    async fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        self.tx
            .send(*frame)
            .map_err(|_| TransportError::Send(peer_gone()))?;
        TransportCounters::add(&self.counters.sent, 1);
        Ok(())
    }

    async fn recv(&mut self) -> Result<Received, TransportError> {
        // `UnboundedReceiver::recv` is cancel-safe, like the socket transports.
        match self.rx.recv().await {
            Some(frame) => {
                TransportCounters::add(&self.counters.received, 1);
                Ok(Received::classify(frame, realtime_ns()))
            }
            None => {
                TransportCounters::add(&self.counters.rx_errors, 1);
                Err(TransportError::Recv(peer_gone()))
            }
        }
    }

    fn counters(&self) -> Arc<TransportCounters> {
        Arc::clone(&self.counters)
    }

    fn has_bit_timing(&self) -> bool {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::CanId;
    use crate::transport::BusEvent;

    #[tokio::test]
    async fn frames_and_events_cross_in_order() {
        let (mut a, mut b) = MemoryTransport::pair();
        let frames: Vec<CanFrame> = (0..10u8)
            .map(|i| CanFrame::new_data(CanId::Standard(0x100), &[i]).unwrap())
            .collect();
        for f in &frames {
            a.send(f).await.unwrap();
        }
        for f in &frames {
            assert!(
                matches!(b.recv().await.unwrap(), Received::Frame { frame, .. } if frame == *f)
            );
        }
        b.send(&CanFrame::new_error(0x40, [0; 8])).await.unwrap();
        assert!(matches!(
            a.recv().await.unwrap(),
            Received::Event {
                event: BusEvent::BusOff,
                ..
            }
        ));
        assert_eq!(a.counters().snapshot().sent, 10);
        assert_eq!(b.counters().snapshot().received, 10);
        drop(b);
        assert!(a.send(&frames[0]).await.is_err());
        assert!(a.recv().await.is_err());
    }
}
