//! `sono-fake-arm`: the fake arm process (being written).

fn main() {}
