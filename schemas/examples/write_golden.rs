//! Writes the golden buffers: `cargo run -p sightline-schemas --example write_golden -- DIR`.
//! Only for a new generation of golden files; never overwrite a released generation.

use std::path::PathBuf;

fn main() -> std::io::Result<()> {
    let dir = PathBuf::from(
        std::env::args()
            .nth(1)
            .unwrap_or_else(|| "schemas/golden/v2".into()),
    );
    std::fs::create_dir_all(&dir)?;
    for (name, bytes) in sightline_schemas::golden::all() {
        let path = dir.join(name);
        std::fs::write(&path, &bytes)?;
        println!("wrote {} ({} bytes)", path.display(), bytes.len());
    }
    Ok(())
}
