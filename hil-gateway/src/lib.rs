//! Hardware in the loop (paper section 7): the controller runs on an Arduino UNO
//! (ATmega328P, 16 MHz, no FPU) while the plant and the safety filter run on the PC.
//!
//! - [`wire`]: the frame format shared with `firmware/` (postcard + COBS + CRC-16, with
//!   sequence numbers), and a decoder for partial reads that never panics.
//! - [`budget`]: time on the wire per period from baud and frame sizes; the gateway
//!   refuses a configuration the link cannot carry.
//! - [`link`]: the serial port, the Params/Ack handshake and the per-period exchange.
//! - [`probe`]: `hil-gateway probe`, the check to run first with a real board.
//! - [`emulator`]: builds `firmware/` and runs its ELF on an emulated ATmega328P
//!   (simavr) behind a pseudo-terminal.
//! - [`vectors`]: the shared test vectors (`firmware/test/`), generated from Rust.
//!
//! The firmware and its emulator harness live in `firmware/` (see its README section in
//! the project README).

pub mod bench;
pub mod budget;
pub mod emulator;
pub mod gateway;
pub mod link;
pub mod probe;
pub mod proxy;
pub mod vectors;
pub mod wire;
