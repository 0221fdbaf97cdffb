//! Several CAN buses as one: a [`Router`] sends each frame on the bus of the node it is for
//! (or from), broadcasts on every bus, and receives from all of them in turn. The controller
//! and the fake arm code against one [`CanBus`] whatever the bus plan (`[arm] interfaces`).

use core::time::Duration;
use std::time::Instant;

use crate::{BusError, CanBus, CanFrame, ShmBus};
use sono_canopen::bus_load::frame_bits_worst;

/// Where a frame goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Route {
    /// Every bus: NMT for all nodes, SYNC, TIME, the controller's own heartbeat.
    All,
    /// The bus of this node (an index into the router's buses).
    Bus(usize),
    /// A node on no configured bus: dropped (and counted by the caller as a send failure).
    Nowhere,
}

/// Node id to bus index, for CANopen's predefined connection set. Pure.
#[derive(Debug, Clone)]
pub struct RouteTable {
    bus_of: [Option<u8>; 128],
}

impl RouteTable {
    /// A table from `(node id, bus index)` pairs; later pairs win.
    pub fn new(nodes: &[(u8, usize)]) -> Self {
        let mut bus_of = [None; 128];
        for (node, bus) in nodes {
            if let (Some(slot), Ok(bus)) = (bus_of.get_mut(usize::from(*node)), u8::try_from(*bus))
            {
                *slot = Some(bus);
            }
        }
        Self { bus_of }
    }

    /// The bus of `node` (1..=127), if any.
    pub fn bus_of(&self, node: u8) -> Option<usize> {
        self.bus_of
            .get(usize::from(node))
            .copied()
            .flatten()
            .map(usize::from)
    }

    /// Where `frame` goes. A node's PDOs, SDOs, EMCY and heartbeat go on its bus; an NMT
    /// command goes on its target's bus (or every bus for node 0); SYNC (0x080), TIME (0x100)
    /// and heartbeats of nodes on no bus (the controller's own) go on every bus.
    pub fn route(&self, frame: &CanFrame) -> Route {
        let id = frame.id();
        let node = match id {
            0x000 => match frame.data().get(1) {
                Some(0) | None => return Route::All,
                Some(n) => *n,
            },
            0x080 | 0x100 => return Route::All,
            _ => (id & 0x7F) as u8,
        };
        match self.bus_of(node) {
            Some(bus) => Route::Bus(bus),
            // Heartbeats (and EMCY) of a node not on any bus are this endpoint's own: it is on
            // every bus.
            None if (0x700..=0x77F).contains(&id) || (0x081..=0x0FF).contains(&id) => Route::All,
            None => Route::Nowhere,
        }
    }
}

/// Several buses behind one [`CanBus`]. Allocation-free after [`Router::new`].
pub struct Router {
    buses: Buses,
    /// Worst-case bits of every frame sent or received, per bus: the measured load.
    bits: Vec<u64>,
    table: RouteTable,
    /// The bus the next receive starts with (round robin, so no bus starves another).
    next: usize,
}

/// What carries a router's buses.
enum Buses {
    /// One endpoint per bus (SocketCAN interfaces, in-process buses).
    Each(Vec<Box<dyn CanBus>>),
    /// One shared-memory endpoint carrying every bus of the plan: a cycle's frames on all of
    /// them travel as one sample.
    Shared(Box<ShmBus>),
}

impl core::fmt::Debug for Router {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Router")
            .field("buses", &self.bits.len())
            .finish()
    }
}

impl Router {
    /// Routes over `buses` (index = bus index of `table`). Not RT-safe (allocates once).
    pub fn new(buses: Vec<Box<dyn CanBus>>, table: RouteTable) -> Self {
        Self {
            bits: vec![0; buses.len()],
            buses: Buses::Each(buses),
            table,
            next: 0,
        }
    }

    /// Routes over the buses of one shared-memory plan endpoint
    /// ([`ShmBus::open_plan_endpoint`], whose buses start at 0; its bus `i` is bus `i` of
    /// `table`). Not RT-safe.
    pub fn shared(bus: ShmBus, table: RouteTable) -> Self {
        debug_assert_eq!(bus.buses().start, 0, "a plan endpoint's buses start at 0");
        Self {
            bits: vec![0; bus.buses().end],
            buses: Buses::Shared(Box::new(bus)),
            table,
            next: 0,
        }
    }

    /// Worst-case bits of the frames sent and received on each bus so far (this endpoint's
    /// view of the bus's traffic: all of it, for the bus master). RT-safe.
    pub fn bits(&self) -> &[u64] {
        &self.bits
    }

    /// Sends on bus `i`, counting its bits.
    fn send_on(&mut self, i: usize, frame: &CanFrame) -> Result<(), BusError> {
        let sent = match &mut self.buses {
            Buses::Each(buses) => match buses.get_mut(i) {
                Some(bus) => bus.send(frame),
                None => Err(BusError::Undelivered),
            },
            Buses::Shared(bus) => bus.send_on(i, frame),
        };
        if sent.is_ok()
            && let Some(bits) = self.bits.get_mut(i)
        {
            *bits += u64::from(frame_bits_worst(frame.dlc()));
        }
        sent
    }

    fn poll(&mut self) -> Result<Option<(CanFrame, usize)>, BusError> {
        let buses = match &mut self.buses {
            Buses::Each(buses) => buses,
            Buses::Shared(bus) => {
                let received = bus.recv_from(Duration::ZERO)?;
                return Ok(received.map(|(frame, i)| {
                    let i = i.unwrap_or(0);
                    if let Some(bits) = self.bits.get_mut(i) {
                        *bits += u64::from(frame_bits_worst(frame.dlc()));
                    }
                    (frame, i)
                }));
            }
        };
        let n = buses.len();
        for k in 0..n {
            let i = (self.next + k) % n;
            // A failing bus is reported, and the next poll starts past it: it never keeps the
            // others from being read.
            let received = buses[i].recv_timeout(Duration::ZERO).inspect_err(|_| {
                self.next = (i + 1) % n;
            })?;
            if let Some(frame) = received {
                self.next = (i + 1) % n;
                self.bits[i] += u64::from(frame_bits_worst(frame.dlc()));
                return Ok(Some((frame, i)));
            }
        }
        Ok(None)
    }
}

impl CanBus for Router {
    /// Sends on the frame's bus, or on every bus (the first error is returned after trying
    /// them all). RT-safe as the buses are.
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        match self.table.route(frame) {
            Route::Bus(i) => self.send_on(i, frame),
            Route::All => {
                let mut first = Ok(());
                for i in 0..self.bits.len() {
                    if let Err(e) = self.send_on(i, frame)
                        && first.is_ok()
                    {
                        first = Err(e);
                    }
                }
                first
            }
            Route::Nowhere => Err(BusError::Undelivered),
        }
    }

    /// Drains every bus in turn (starting one further each time, so no bus always comes
    /// last), each frame with its bus's index; a bus's persistent error ends only its drain.
    fn drain(&mut self, max: usize, each: &mut crate::Drained<'_>) -> usize {
        let bits = &mut self.bits;
        match &mut self.buses {
            Buses::Shared(bus) => bus.drain(max, &mut |r| {
                if let Ok((frame, i)) = &r
                    && let Some(b) = bits.get_mut(i.unwrap_or(0))
                {
                    *b += u64::from(frame_bits_worst(frame.dlc()));
                }
                each(r.map(|(frame, i)| (frame, Some(i.unwrap_or(0)))));
            }),
            Buses::Each(buses) => {
                let n = buses.len();
                let mut taken = 0;
                for k in 0..n {
                    let i = (self.next + k) % n;
                    let bits = &mut bits[i];
                    taken += buses[i].drain(max - taken, &mut |r| match r {
                        Ok((frame, _)) => {
                            *bits += u64::from(frame_bits_worst(frame.dlc()));
                            each(Ok((frame, Some(i))));
                        }
                        Err(e) => each(Err(e)),
                    });
                }
                self.next = (self.next + 1) % n.max(1);
                taken
            }
        }
    }

    /// Flushes every bus (the first error is returned after trying them all).
    fn flush(&mut self) -> Result<(), BusError> {
        match &mut self.buses {
            Buses::Shared(bus) => bus.flush(),
            Buses::Each(buses) => {
                let mut first = Ok(());
                for bus in buses {
                    if let Err(e) = bus.flush()
                        && first.is_ok()
                    {
                        first = Err(e);
                    }
                }
                first
            }
        }
    }

    /// The next frame of any bus, in turn; errors as the bus gave them. With `Duration::ZERO`
    /// one RT-safe pass over the buses.
    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, BusError> {
        Ok(self.recv_from(timeout)?.map(|(f, _)| f))
    }

    fn recv_from(
        &mut self,
        timeout: Duration,
    ) -> Result<Option<(CanFrame, Option<usize>)>, BusError> {
        if let Some((frame, bus)) = self.poll()? {
            return Ok(Some((frame, Some(bus))));
        }
        if timeout.is_zero() {
            return Ok(None);
        }
        let start = Instant::now();
        loop {
            if let Some((frame, bus)) = self.poll()? {
                return Ok(Some((frame, Some(bus))));
            }
            let waited = start.elapsed();
            if waited >= timeout {
                return Ok(None);
            }
            std::thread::sleep(Duration::from_micros(50).min(timeout - waited));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::MemoryHub;

    fn frame(id: u16, data: &[u8]) -> CanFrame {
        CanFrame::new(u32::from(id), data).unwrap()
    }

    fn table() -> RouteTable {
        RouteTable::new(&[(1, 0), (2, 0), (3, 1), (16, 2)])
    }

    #[test]
    fn node_traffic_goes_on_the_nodes_bus_and_broadcasts_on_every_bus() {
        let t = table();
        assert_eq!(
            t.route(&frame(0x203, &[0; 6])),
            Route::Bus(1),
            "RPDO1 of node 3"
        );
        assert_eq!(
            t.route(&frame(0x190, &[0; 8])),
            Route::Bus(2),
            "the sensor's TPDO1"
        );
        assert_eq!(
            t.route(&frame(0x601, &[0; 8])),
            Route::Bus(0),
            "SDO request to node 1"
        );
        assert_eq!(
            t.route(&frame(0x583, &[0; 8])),
            Route::Bus(1),
            "SDO answer of node 3"
        );
        assert_eq!(
            t.route(&frame(0x000, &[0x01, 3])),
            Route::Bus(1),
            "NMT start node 3"
        );
        assert_eq!(
            t.route(&frame(0x000, &[0x01, 0])),
            Route::All,
            "NMT start all"
        );
        assert_eq!(t.route(&frame(0x080, &[])), Route::All, "SYNC");
        assert_eq!(
            t.route(&frame(0x77F, &[5])),
            Route::All,
            "the controller's heartbeat"
        );
        assert_eq!(
            t.route(&frame(0x205, &[0; 6])),
            Route::Nowhere,
            "node 5 is on no bus"
        );
    }

    #[test]
    fn a_router_sends_each_frame_where_it_belongs_and_receives_from_every_bus() {
        let hubs: Vec<MemoryHub> = (0..3).map(|_| MemoryHub::new()).collect();
        let mut far: Vec<_> = hubs.iter().map(MemoryHub::endpoint).collect();
        let buses: Vec<Box<dyn CanBus>> = hubs
            .iter()
            .map(|h| Box::new(h.endpoint()) as Box<dyn CanBus>)
            .collect();
        let mut r = Router::new(buses, table());
        r.send(&frame(0x203, &[1; 6])).unwrap();
        r.send(&frame(0x080, &[])).unwrap();
        let got = |b: &mut crate::MemoryBus| {
            std::iter::from_fn(|| b.recv_timeout(Duration::ZERO).unwrap())
                .map(|f| f.id())
                .collect::<Vec<_>>()
        };
        assert_eq!(got(&mut far[0]), [0x080]);
        assert_eq!(got(&mut far[1]), [0x203, 0x080]);
        assert_eq!(got(&mut far[2]), [0x080]);
        far[2].send(&frame(0x190, &[0; 8])).unwrap();
        far[0].send(&frame(0x181, &[0; 6])).unwrap();
        let mut ids: Vec<_> = std::iter::from_fn(|| r.recv_timeout(Duration::ZERO).unwrap())
            .map(|f| f.id())
            .collect();
        ids.sort_unstable();
        assert_eq!(ids, [0x181, 0x190]);
    }

    /// A bus that is gone (an unplugged adapter).
    struct Gone;

    impl CanBus for Gone {
        fn send(&mut self, _: &CanFrame) -> Result<(), BusError> {
            Err(BusError::Closed)
        }

        fn recv_timeout(&mut self, _: Duration) -> Result<Option<CanFrame>, BusError> {
            Err(BusError::Closed)
        }
    }

    #[test]
    fn a_failing_bus_never_keeps_the_others_from_being_read() {
        let hub = MemoryHub::new();
        let mut far = hub.endpoint();
        let buses: Vec<Box<dyn CanBus>> = vec![Box::new(Gone), Box::new(hub.endpoint())];
        let mut r = Router::new(buses, RouteTable::new(&[(1, 0), (2, 1)]));
        far.send(&frame(0x182, &[0; 6])).unwrap();
        far.send(&frame(0x282, &[0; 4])).unwrap();
        // As the controller's loop reads: until an error that is not a report, once a tick.
        let mut got = Vec::new();
        for _tick in 0..4 {
            loop {
                match r.recv_timeout(Duration::ZERO) {
                    Ok(Some(f)) => got.push(f.id()),
                    Ok(None) => break,
                    Err(e) => {
                        assert_eq!(e, BusError::Closed);
                        break;
                    }
                }
            }
        }
        assert_eq!(got, [0x182, 0x282]);
    }
}
