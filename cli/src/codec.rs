//! `sightline codec`: depth codec tools over `sightline-perception`.
//!
//! `sightline codec bench FILE.png... [--json]` reads 16-bit greyscale depth PNGs (the usual
//! recorded-depth format, e.g. TUM RGB-D's) and reports, per codec, the compression ratio
//! and the encode and decode speed, checking that every round trip is lossless.

use std::io::BufReader;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, anyhow};
use serde::Serialize;
use sightline_perception::{DepthCodec, DepthDecoder, DepthEncoder};

use crate::exit::CliError;

#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, clap::Subcommand)]
enum Command {
    /// Compression ratio and encode/decode MB/s of every depth codec on 16-bit depth PNGs.
    Bench(BenchArgs),
}

#[derive(Debug, clap::Args)]
struct BenchArgs {
    /// 16-bit greyscale PNG depth images.
    #[arg(required = true)]
    files: Vec<PathBuf>,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
    /// zstd level for the zstd codecs.
    #[arg(long, default_value_t = sightline_perception::codec::DEFAULT_ZSTD_LEVEL)]
    zstd_level: i32,
    /// Timed repetitions per codec and file (the median is reported).
    #[arg(long, default_value_t = 15, value_parser = clap::value_parser!(u32).range(1..=10_000))]
    repeat: u32,
}

pub fn run(args: Args) -> Result<(), CliError> {
    match args.command {
        Command::Bench(args) => bench(args),
    }
}

#[derive(Debug, Serialize)]
struct CodecResult {
    codec: DepthCodec,
    raw_bytes: usize,
    encoded_bytes: usize,
    ratio: f64,
    encode_mb_per_s: f64,
    decode_mb_per_s: f64,
    lossless: bool,
}

#[derive(Debug, Serialize)]
struct FileResult {
    file: PathBuf,
    width: u32,
    height: u32,
    codecs: Vec<CodecResult>,
}

#[derive(Debug, Serialize)]
struct Report {
    files: Vec<FileResult>,
    /// Per codec over all files: total raw bytes over total encoded bytes, and total raw
    /// bytes over total median time.
    total: Vec<CodecResult>,
}

/// Reads a 16-bit greyscale PNG as row-major `u16` pixels.
fn read_depth_png(path: &Path) -> anyhow::Result<(u32, u32, Vec<u16>)> {
    let file = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
    let mut decoder = png::Decoder::new(BufReader::new(file));
    decoder.set_transformations(png::Transformations::IDENTITY);
    let mut reader = decoder
        .read_info()
        .with_context(|| format!("reading {} as PNG", path.display()))?;
    let info = reader.info();
    let (width, height) = (info.width, info.height);
    if info.color_type != png::ColorType::Grayscale || info.bit_depth != png::BitDepth::Sixteen {
        return Err(anyhow!(
            "{} is {:?} {:?}, not a 16-bit greyscale depth image",
            path.display(),
            info.color_type,
            info.bit_depth
        ));
    }
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| anyhow!("{}: image too large", path.display()))?;
    let mut bytes = vec![0u8; size];
    let frame = reader
        .next_frame(&mut bytes)
        .with_context(|| format!("decoding {}", path.display()))?;
    let expected = width as usize * height as usize * 2;
    let data = bytes
        .get(..frame.buffer_size())
        .filter(|d| d.len() == expected)
        .ok_or_else(|| anyhow!("{}: unexpected frame size", path.display()))?;
    // PNG stores 16-bit samples big-endian.
    let pixels = data
        .chunks_exact(2)
        .map(|b| u16::from_be_bytes([b[0], b[1]]))
        .collect();
    Ok((width, height, pixels))
}

fn median_s(times: &mut [f64]) -> f64 {
    sightline_robot::stats::quantile_of(times, 0.5)
}

fn bench(args: BenchArgs) -> Result<(), CliError> {
    let mut encoder = DepthEncoder::new(args.zstd_level).map_err(CliError::usage)?;
    let mut decoder = DepthDecoder::new().map_err(CliError::failure)?;
    let mut files = Vec::new();
    let mut totals: Vec<(usize, usize, f64, f64, bool)> = vec![(0, 0, 0.0, 0.0, true); 4];
    let mut failures = Vec::new();
    for path in &args.files {
        let (width, height, pixels) = read_depth_png(path).map_err(CliError::usage)?;
        let raw_bytes = pixels.len() * 2;
        let mut payload = Vec::new();
        let mut back = vec![0u16; pixels.len()];
        let mut codecs = Vec::new();
        for (slot, codec) in DepthCodec::ALL.into_iter().enumerate() {
            let mut encode_s = Vec::new();
            let mut decode_s = Vec::new();
            let mut lossless = true;
            for _ in 0..args.repeat {
                let t = Instant::now();
                encoder
                    .encode_into(codec, &pixels, &mut payload)
                    .map_err(CliError::failure)?;
                encode_s.push(t.elapsed().as_secs_f64());
                back.fill(0);
                let t = Instant::now();
                let decoded = decoder.decode_into(codec, &payload, &mut back);
                decode_s.push(t.elapsed().as_secs_f64());
                lossless &= decoded.is_ok() && back == pixels;
            }
            if !lossless {
                failures.push(format!(
                    "{}: {codec} round trip is not lossless",
                    path.display()
                ));
            }
            let (encode, decode) = (median_s(&mut encode_s), median_s(&mut decode_s));
            let total = &mut totals[slot];
            total.0 += raw_bytes;
            total.1 += payload.len();
            total.2 += encode;
            total.3 += decode;
            total.4 &= lossless;
            codecs.push(result(
                codec,
                raw_bytes,
                payload.len(),
                encode,
                decode,
                lossless,
            ));
        }
        files.push(FileResult {
            file: path.clone(),
            width,
            height,
            codecs,
        });
    }
    let total = DepthCodec::ALL
        .into_iter()
        .zip(&totals)
        .map(|(codec, t)| result(codec, t.0, t.1, t.2, t.3, t.4))
        .collect();
    let report = Report { files, total };
    if args.json {
        let text = serde_json::to_string_pretty(&report).map_err(CliError::failure)?;
        println!("{text}");
    } else {
        print_table(&report);
    }
    if failures.is_empty() {
        Ok(())
    } else {
        Err(CliError::failure(anyhow!(failures.join("; "))))
    }
}

fn result(
    codec: DepthCodec,
    raw_bytes: usize,
    encoded_bytes: usize,
    encode_s: f64,
    decode_s: f64,
    lossless: bool,
) -> CodecResult {
    let mb_per_s = |s: f64| {
        if s > 0.0 {
            raw_bytes as f64 / s / 1e6
        } else {
            0.0
        }
    };
    CodecResult {
        codec,
        raw_bytes,
        encoded_bytes,
        ratio: raw_bytes as f64 / encoded_bytes.max(1) as f64,
        encode_mb_per_s: mb_per_s(encode_s),
        decode_mb_per_s: mb_per_s(decode_s),
        lossless,
    }
}

fn print_table(report: &Report) {
    let rows = |results: &[CodecResult]| {
        for r in results {
            println!(
                "  {:<9} {:>7.2}:1 {:>10} B {:>9.0} MB/s {:>9.0} MB/s  {}",
                r.codec.name(),
                r.ratio,
                r.encoded_bytes,
                r.encode_mb_per_s,
                r.decode_mb_per_s,
                if r.lossless {
                    "lossless"
                } else {
                    "NOT LOSSLESS"
                }
            );
        }
    };
    println!("  codec        ratio      bytes        encode        decode");
    for file in &report.files {
        println!("{} ({}x{})", file.file.display(), file.width, file.height);
        rows(&file.codecs);
    }
    if report.files.len() > 1 {
        println!("all files");
        rows(&report.total);
    }
}
