//! `impaired-link`: a fault actor for the compose tests, standing in for the network between
//! two hosts. It relays every TCP connection made to `--listen` to `--upstream`, and can
//! hold every chunk it relays, in both directions, for `--delay-ms` before passing it on
//! (order kept): the added latency `tc netem delay` would give, for kernels without netem.
//! Packet loss is left to the kernel (`iptables -m statistic` in its network namespace).
//!
//! SIGUSR1 turns the delay on, SIGUSR2 off (`docker kill -s USR1 <container>`); each change
//! is printed. SIGTERM/SIGINT end it.

use std::io::{Read, Write};
use std::net::{Shutdown, TcpListener, TcpStream, ToSocketAddrs};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{Context, anyhow};
use clap::Parser;

#[derive(Debug, Parser)]
#[command(name = "impaired-link", about = "A TCP relay that can add latency")]
struct Args {
    /// Where to accept connections.
    #[arg(long, default_value = "0.0.0.0:7447")]
    listen: String,
    /// Where to relay them (host:port, resolved at each connection).
    #[arg(long)]
    upstream: String,
    /// The latency SIGUSR1 adds, each way (ms).
    #[arg(long, default_value_t = 100)]
    delay_ms: u64,
    /// Start with the delay on.
    #[arg(long)]
    delayed: bool,
}

/// Copies `from` to `to`, each chunk held until `delay` after it was read.
fn pump(mut from: TcpStream, to: TcpStream, delay: Arc<AtomicU64>) {
    let (tx, rx) = mpsc::channel::<(Instant, Vec<u8>)>();
    let mut out = to;
    let closer = out.try_clone().ok();
    let writer = std::thread::spawn(move || {
        for (due, chunk) in rx {
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            }
            if out.write_all(&chunk).is_err() {
                break;
            }
        }
    });
    let mut buf = vec![0u8; 64 << 10];
    loop {
        match from.read(&mut buf) {
            Ok(0) | Err(_) => break,
            Ok(n) => {
                let due = Instant::now() + Duration::from_millis(delay.load(Ordering::Relaxed));
                if tx.send((due, buf[..n].to_vec())).is_err() {
                    break;
                }
            }
        }
    }
    drop(tx);
    let _ = writer.join();
    // One direction ended: end the connection both ways.
    let _ = from.shutdown(Shutdown::Both);
    if let Some(c) = closer {
        let _ = c.shutdown(Shutdown::Both);
    }
}

fn relay(client: TcpStream, upstream: &str, delay: Arc<AtomicU64>) -> anyhow::Result<()> {
    let address = upstream
        .to_socket_addrs()
        .with_context(|| format!("resolving {upstream}"))?
        .next()
        .ok_or_else(|| anyhow!("{upstream} has no address"))?;
    // A timeout on a connect inside the test's own network: 3 s means the far side is gone.
    let server = TcpStream::connect_timeout(&address, Duration::from_secs(3))
        .with_context(|| format!("connecting to {upstream}"))?;
    for s in [&client, &server] {
        s.set_nodelay(true)?;
    }
    let (c2, s2) = (client.try_clone()?, server.try_clone()?);
    let d2 = Arc::clone(&delay);
    std::thread::spawn(move || pump(client, server, delay));
    std::thread::spawn(move || pump(s2, c2, d2));
    Ok(())
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let delay = Arc::new(AtomicU64::new(if args.delayed { args.delay_ms } else { 0 }));
    let listener =
        TcpListener::bind(&args.listen).with_context(|| format!("listening on {}", args.listen))?;
    println!(
        "impaired-link: {} -> {}, delay {} ms",
        args.listen,
        args.upstream,
        delay.load(Ordering::Relaxed)
    );
    {
        let delay = Arc::clone(&delay);
        let upstream = args.upstream.clone();
        std::thread::spawn(move || {
            for client in listener.incoming() {
                let Ok(client) = client else { continue };
                if let Err(e) = relay(client, &upstream, Arc::clone(&delay)) {
                    eprintln!("impaired-link: {e:#}");
                }
            }
        });
    }
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the runtime")?;
    runtime.block_on(async {
        use tokio::signal::unix::{SignalKind, signal};
        let mut on = signal(SignalKind::user_defined1())?;
        let mut off = signal(SignalKind::user_defined2())?;
        let mut term = signal(SignalKind::terminate())?;
        loop {
            tokio::select! {
                _ = on.recv() => {
                    delay.store(args.delay_ms, Ordering::Relaxed);
                    println!("impaired-link: delay {} ms", args.delay_ms);
                }
                _ = off.recv() => {
                    delay.store(0, Ordering::Relaxed);
                    println!("impaired-link: delay 0 ms");
                }
                _ = term.recv() => break,
                _ = tokio::signal::ctrl_c() => break,
            }
        }
        anyhow::Ok(())
    })
}
