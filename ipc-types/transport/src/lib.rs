//! Thin typed layer over iceoryx2 used by every sono process.
