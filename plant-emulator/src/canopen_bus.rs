//! The CANopen devices the emulator hosts on one bus, without I/O: one [`CanopenValve`] for a
//! CiA 401 module (one channel pair per spool) or a one-spool CiA 408 valve, and one CiA 408
//! valve per spool (node `node_id + slot`) when the valve has two, each with its own spool.

use canopen::{Frame, NodeId};

use crate::canopen_valve::{CanopenError, CanopenValve, ValveEvent};
use crate::emulator::config::MAX_EMULATOR_AXES;
use crate::emulator::EmulatorConfig;
use crate::faults::FaultPlan;
use can_protocol::profile::Profile;

/// The nodes on the bus, slot 0 first.
#[derive(Debug)]
pub struct CanopenBus {
    nodes: Vec<CanopenValve>,
}

impl CanopenBus {
    /// The devices `cfg` describes: a CiA 408 valve of `axes = 2` is two valves (nodes
    /// `node_id` and `node_id + 1`), spool i with `[spools.i]`'s parameters; the fault plan's
    /// device faults (no boot-up, SDO abort or silence, reset, heartbeat, EMCY, FAULT, TPDO stop)
    /// act on one valve, `[faults] node` (default the first), so a fault row names one node.
    pub fn new(cfg: &EmulatorConfig) -> Result<Self, CanopenError> {
        let axes = cfg.axes.clamp(1, MAX_EMULATOR_AXES);
        let slots = if cfg.device.profile == Profile::Cia408 {
            axes
        } else {
            1
        };
        let node_of = |slot| can_protocol::profile::axis_node_id(cfg.device.node_id, slot);
        let faulted = match cfg.faults.node {
            None => 0,
            Some(n) => (0..slots)
                .position(|slot| node_of(slot) == Some(n))
                .ok_or_else(|| CanopenError::FaultNode {
                    node: n,
                    nodes: (0..slots)
                        .filter_map(node_of)
                        .map(|id| id.to_string())
                        .collect::<Vec<_>>()
                        .join(", "),
                })?,
        };
        if slots == 1 {
            return Ok(Self {
                nodes: vec![CanopenValve::new(cfg)?],
            });
        }
        let nodes = (0..axes)
            .map(|slot| {
                let node_id = node_of(slot).ok_or(CanopenError::Node(cfg.device.node_id))?;
                let mut one = cfg.clone();
                one.axes = 1;
                one.device.node_id = node_id;
                one.plant = cfg.spool_plant(slot);
                one.spools.clear();
                if slot != faulted {
                    one.faults = FaultPlan {
                        seed: cfg.faults.seed,
                        ..FaultPlan::default()
                    };
                }
                CanopenValve::new(&one)
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self { nodes })
    }

    /// The nodes, slot 0 (axis 0's) first.
    pub fn nodes(&self) -> &[CanopenValve] {
        &self.nodes
    }

    /// Slot 0's node (the one device of a one-node bus).
    pub fn first(&self) -> &CanopenValve {
        &self.nodes[0]
    }

    /// Slot 0's node, to change (tests).
    pub fn first_mut(&mut self) -> &mut CanopenValve {
        &mut self.nodes[0]
    }

    /// The spools behind the devices (a module's channel pairs, or one per valve).
    pub fn axes(&self) -> usize {
        self.nodes.iter().map(CanopenValve::axes).sum()
    }

    /// Every node's initialisation ends (boot-up, unless the plan says `no_boot`).
    pub fn power_on(&mut self, now_ns: u64) {
        for n in &mut self.nodes {
            n.power_on(now_ns);
        }
    }

    /// A frame on the bus reaches every node (each takes what is addressed to it).
    pub fn handle_frame(&mut self, now_ns: u64, frame: &Frame) {
        for n in &mut self.nodes {
            n.handle_frame(now_ns, frame);
        }
    }

    /// Advances every node's clock.
    pub fn handle_timeout(&mut self, now_ns: u64) {
        for n in &mut self.nodes {
            if n.poll_timeout().is_some_and(|t| t <= now_ns) {
                n.handle_timeout(now_ns);
            }
        }
    }

    /// The next frame any node sends (slot order).
    #[must_use]
    pub fn poll_transmit(&mut self) -> Option<Frame> {
        self.nodes.iter_mut().find_map(CanopenValve::poll_transmit)
    }

    /// The next event of any node, with its node.
    #[must_use]
    pub fn poll_event(&mut self) -> Option<(NodeId, ValveEvent)> {
        self.nodes
            .iter_mut()
            .find_map(|n| n.poll_event().map(|e| (n.node(), e)))
    }

    /// When [`Self::handle_timeout`] must next be called.
    #[must_use]
    pub fn poll_timeout(&self) -> Option<u64> {
        self.nodes
            .iter()
            .filter_map(CanopenValve::poll_timeout)
            .min()
    }
}
