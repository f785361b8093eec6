//! Where the Zenoh loop's time goes (`supervisor bench`, part of the round trip): a bare
//! Zenoh ping-pong of the loop's payloads (`pingpong.rs`, woken as the loop is, and with
//! the echo answering inside Zenoh's callback), each of its hops on one clock, and the
//! one hop the Zenoh loop and the socket loop share: the state from its send until the
//! controller holds it. The difference between the floor's two forms is the hand-off
//! from Zenoh's receive thread to the waiting one; the difference between the floor and
//! the loop is what the loop's three processes add.

use std::io::Write;

use serde::Serialize;

use super::round_trip::{ratio_line, row};
use super::rounds::{Measured, Spread};
use super::Stats;

/// The Zenoh loop taken apart, each figure measured in every round.
#[derive(Debug, Clone, Serialize)]
pub struct ZenohHops {
    /// The ping-pong, its echo waiting as the loop's controller does: Zenoh's callback
    /// queues each sample and wakes the thread.
    pub floor: Measured,
    /// The same with the echo answering inside Zenoh's callback (no queue, no wake-up
    /// on its side): the least a Zenoh round trip costs here.
    pub floor_in_callback: Measured,
    /// The floor's put alone, on the sender's thread (its TCP write included).
    pub put: Measured,
    /// The floor's ping sent → the echo's waiting thread holds it.
    pub to_thread: Measured,
    /// The in-callback floor's ping sent → Zenoh's callback holds it.
    pub to_callback: Measured,
    /// The in-callback floor's pong (put from inside Zenoh's runtime, through tokio's
    /// `block_in_place`) → the leader's waiting thread holds it.
    pub back_from_callback: Measured,
    /// The floor's pong sent → the leader's waiting thread holds it.
    pub back: Measured,
    /// The Zenoh loop's state published → the controller holds it.
    pub loop_state: Measured,
    /// The socket loop's state written → the controller's read returns.
    pub socket_state: Measured,
    /// Zenoh floor / socket loop at p50: Zenoh alone against the socket.
    pub floor_over_socket_p50: Spread,
    /// Zenoh loop / Zenoh floor at p50: what the loop adds over Zenoh alone.
    pub loop_over_zenoh_floor_p50: Spread,
    /// The floor's ping to the echo's thread / to its callback at p50: the hand-off.
    pub thread_over_callback_p50: Spread,
    /// The hop both loops make, the state's: Zenoh loop / socket loop at p50.
    pub state_hop_over_socket_p50: Spread,
}

impl ZenohHops {
    /// The hops from what the rounds measured; the ratios against the socket loop's and
    /// the Zenoh loop's round trips.
    pub fn of(
        [floor, floor_in_callback, put, to_thread]: [Measured; 4],
        [to_callback, back_from_callback, back]: [Measured; 3],
        [loop_state, socket_state]: [Measured; 2],
        socket_loop: &Measured,
        loop_zenoh: &Measured,
    ) -> ZenohHops {
        let p50: fn(&Stats) -> f64 = |s| s.p50_us;
        ZenohHops {
            floor_over_socket_p50: floor.over(socket_loop, p50),
            loop_over_zenoh_floor_p50: loop_zenoh.over(&floor, p50),
            thread_over_callback_p50: to_thread.over(&to_callback, p50),
            state_hop_over_socket_p50: loop_state.over(&socket_state, p50),
            floor,
            floor_in_callback,
            put,
            to_thread,
            to_callback,
            back_from_callback,
            back,
            loop_state,
            socket_state,
        }
    }
}

/// The rows and ratios, under the round-trip table's transport rows.
pub fn print(out: &mut impl Write, z: &ZenohHops) {
    let _ = writeln!(out, "where zenoh's time goes");
    row(out, "zenoh floor", &z.floor);
    row(out, "zenoh floor, in callback", &z.floor_in_callback);
    ratio_line(out, "zenoh floor/socket", &z.floor_over_socket_p50, None);
    ratio_line(out, "zenoh/zenoh floor", &z.loop_over_zenoh_floor_p50, None);
    row(out, "hop: zenoh floor's put()", &z.put);
    row(out, "hop: zenoh floor → callback", &z.to_callback);
    row(out, "hop: zenoh floor → thread", &z.to_thread);
    ratio_line(out, "thread/callback", &z.thread_over_callback_p50, None);
    row(out, "hop: zenoh floor, back", &z.back);
    row(out, "hop: in callback, back", &z.back_from_callback);
    row(out, "hop: zenoh loop's state", &z.loop_state);
    row(out, "hop: socket loop's state", &z.socket_state);
    ratio_line(out, "zenoh hop/socket hop", &z.state_hop_over_socket_p50, None);
}
