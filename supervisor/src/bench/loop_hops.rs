//! Where the iceoryx2 loop's time goes over its floor (`supervisor bench`, part of the
//! round trip): the floor's two hops, the floor again with the loop's buffers and with a
//! third process reading every sample as the supervisor's ledger reads the loop's, and
//! the loop's own state hop and law. The loop differs from its floor in exactly these:
//! its buffers, its third reader, its law and physics.

use std::io::Write;

use serde::Serialize;

use super::pingpong::ReaderOrder;
use super::round_trip::{ratio_line, row};
use super::rounds::{Measured, Spread};
use super::Stats;

/// The iceoryx2 loop against its floor, each figure measured in every round.
#[derive(Debug, Clone, Serialize)]
pub struct LoopHops {
    /// The floor's ping sent → the echo holds it.
    pub floor_ping: Measured,
    /// The floor's pong sent → the leader holds it.
    pub floor_pong: Measured,
    /// The floor with each subscriber holding the loop's buffer (the whole run in
    /// lockstep) instead of the smallest.
    pub floor_hold: Measured,
    /// The floor with the loop's buffers and a third process, subscribed last, that
    /// takes every ping and pong off the bus once a millisecond, as the supervisor does.
    pub floor_reader: Measured,
    /// When that reader subscribed: last (as the supervisor does) or first.
    pub reader_subscribed: ReaderOrder,
    /// Its ping sent → the echo holds it.
    pub floor_reader_ping: Measured,
    /// Its pong sent → the leader holds it.
    pub floor_reader_pong: Measured,
    /// The loop's state published → the controller holds it.
    pub loop_state: Measured,
    /// The controller's law, from the state held to the control built.
    pub loop_compute: Measured,
    /// Floor with the loop's buffers / floor at p50.
    pub hold_over_floor_p50: Spread,
    /// Floor with a reader / floor with the loop's buffers at p50: what the third reader costs.
    pub reader_over_hold_p50: Spread,
    /// Loop / floor with a reader at p50: what the law, physics and loop code cost.
    pub loop_over_reader_p50: Spread,
    /// The loop's state hop / the floor's ping at p50.
    pub state_hop_over_ping_p50: Spread,
}

impl LoopHops {
    /// The hops from what the rounds measured, against the loop's round trip.
    pub fn of(
        [floor_ping, floor_pong, floor_hold]: [Measured; 3],
        [floor_reader, floor_reader_ping, floor_reader_pong]: [Measured; 3],
        [loop_state, loop_compute]: [Measured; 2],
        (floor, loop_iceoryx2): (&Measured, &Measured),
        reader_subscribed: ReaderOrder,
    ) -> LoopHops {
        let p50: fn(&Stats) -> f64 = |s| s.p50_us;
        LoopHops {
            hold_over_floor_p50: floor_hold.over(floor, p50),
            reader_over_hold_p50: floor_reader.over(&floor_hold, p50),
            loop_over_reader_p50: loop_iceoryx2.over(&floor_reader, p50),
            state_hop_over_ping_p50: loop_state.over(&floor_ping, p50),
            floor_ping,
            floor_pong,
            floor_hold,
            floor_reader,
            reader_subscribed,
            floor_reader_ping,
            floor_reader_pong,
            loop_state,
            loop_compute,
        }
    }
}

/// The rows and ratios, under the loop's and the floor's rows.
pub fn print(out: &mut impl Write, h: &LoopHops) {
    let _ = writeln!(out, "where the loop's time goes over its floor");
    row(out, "floor, the loop's buffers", &h.floor_hold);
    ratio_line(out, "loop's buffers/floor", &h.hold_over_floor_p50, None);
    let when = match h.reader_subscribed {
        ReaderOrder::First => "floor, with a reader first",
        ReaderOrder::Last => "floor, with a reader",
    };
    row(out, when, &h.floor_reader);
    ratio_line(out, "with a reader/loop's buffers", &h.reader_over_hold_p50, None);
    ratio_line(out, "loop/floor with a reader", &h.loop_over_reader_p50, None);
    row(out, "hop: floor's ping", &h.floor_ping);
    row(out, "hop: floor's pong", &h.floor_pong);
    row(out, "hop: with a reader, ping", &h.floor_reader_ping);
    row(out, "hop: with a reader, pong", &h.floor_reader_pong);
    row(out, "hop: loop's state", &h.loop_state);
    ratio_line(out, "loop's state hop/floor's ping", &h.state_hop_over_ping_p50, None);
    row(out, "loop's law (controller compute)", &h.loop_compute);
}
