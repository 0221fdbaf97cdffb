//! Wire messages between the sono processes: repr(C), zero-copy, validated on receipt.
