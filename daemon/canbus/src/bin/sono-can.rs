//! `sono-can`: candump-like tool for the sono CAN buses (to come).

fn main() {}
