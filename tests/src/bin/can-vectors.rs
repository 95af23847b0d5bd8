//! Prints the codec's test vectors as JSON lines (id, data hex, physical signal values), for
//! the cantools cross-check in `tools/tests/test_dbc.py`.
use std::io::Write;

fn main() -> std::io::Result<()> {
    if std::env::args().any(|a| a == "--help" || a == "-h") {
        println!("Usage: can-vectors\n\nPrints one JSON object per emitted CAN frame: id, data (hex) and the");
        println!("physical value of every DBC signal as the Rust codec decodes it.");
        return Ok(());
    }
    let mut out = std::io::stdout().lock();
    for v in tests::can_vectors() {
        writeln!(out, "{}", v.to_json())?;
    }
    Ok(())
}
