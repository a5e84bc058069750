//! `pifpaf bench serve`: a load test of a running `pifpaf serve` (loopback or any URL): N
//! concurrent clients post images for M requests (or for a duration), and the latency
//! percentiles, throughput, errors and lost responses are printed; with `--pid` the server's
//! resident memory is sampled every second (a soak: it should stay flat). The last line is the
//! summary as JSON.

use std::io::Read;
use std::path::PathBuf;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};

#[derive(Debug, clap::Args)]
pub struct ServeBench {
    /// The endpoint to post to, e.g. `http://127.0.0.1:8080/v1/predict?long_edge=321`.
    #[arg(long)]
    url: String,
    /// Images to post, in turn.
    #[arg(required = true)]
    images: Vec<PathBuf>,
    /// Concurrent clients, each one request at a time.
    #[arg(long, default_value_t = 4)]
    clients: usize,
    /// Requests in all (with --duration-s: at most).
    #[arg(long, default_value_t = 100)]
    requests: u64,
    /// Go on until this many seconds have passed (a soak), or the requests are done.
    #[arg(long)]
    duration_s: Option<f64>,
    /// The server's process id: its resident memory (VmRSS) is sampled every second.
    #[arg(long)]
    pid: Option<u32>,
    /// A request's time limit, in seconds; beyond, it is counted lost.
    #[arg(long, default_value_t = 120.0)]
    timeout_s: f64,
}

/// What the clients saw.
#[derive(Default)]
struct Tally {
    latencies: Vec<Duration>,
    errors: Vec<u16>,
    lost: Vec<String>,
}

pub fn run(bench: &ServeBench) -> Result<()> {
    if bench.clients == 0 {
        bail!("--clients 0: no client");
    }
    let bodies: Vec<Vec<u8>> = bench
        .images
        .iter()
        .map(|p| std::fs::read(p).with_context(|| format!("cannot read {}", p.display())))
        .collect::<Result<_>>()?;
    let config = ureq::Agent::config_builder()
        .http_status_as_error(false)
        .timeout_global(Some(Duration::from_secs_f64(bench.timeout_s)))
        .build();
    let agent: ureq::Agent = config.into();
    let next = AtomicU64::new(0);
    let tally = Mutex::new(Tally::default());
    let deadline = bench.duration_s.map(|s| Instant::now() + Duration::from_secs_f64(s));
    let rss = Mutex::new(Vec::new());
    let started = Instant::now();
    let done = std::sync::atomic::AtomicBool::new(false);
    std::thread::scope(|scope| {
        if let Some(pid) = bench.pid {
            let (done, rss) = (&done, &rss);
            scope.spawn(move || {
                while !done.load(Ordering::SeqCst) {
                    if let Some(kib) = resident_kib(pid) {
                        rss.lock().unwrap_or_else(|e| e.into_inner()).push(kib);
                    }
                    std::thread::sleep(Duration::from_secs(1));
                }
            });
        }
        let clients: Vec<_> = (0..bench.clients)
            .map(|_| {
                scope.spawn(|| {
                    loop {
                        let k = next.fetch_add(1, Ordering::SeqCst);
                        if k >= bench.requests || deadline.is_some_and(|d| Instant::now() >= d) {
                            return;
                        }
                        let body = &bodies[(k % bodies.len() as u64) as usize];
                        let sent = Instant::now();
                        let answer = agent.post(&bench.url).content_type("image/jpeg").send(&body[..]);
                        let outcome = answer.map_err(|e| e.to_string()).and_then(|response| {
                            let status = response.status().as_u16();
                            let mut text = Vec::new();
                            response.into_body().into_reader().read_to_end(&mut text).map_err(|e| e.to_string())?;
                            Ok(status)
                        });
                        let took = sent.elapsed();
                        let mut tally = tally.lock().unwrap_or_else(|e| e.into_inner());
                        match outcome {
                            Ok(200) => tally.latencies.push(took),
                            Ok(status) => tally.errors.push(status),
                            Err(error) => tally.lost.push(error),
                        }
                    }
                })
            })
            .collect();
        for client in clients {
            let _ = client.join();
        }
        done.store(true, Ordering::SeqCst);
    });
    let wall = started.elapsed();
    let mut tally = tally.into_inner().unwrap_or_else(|e| e.into_inner());
    let rss = rss.into_inner().unwrap_or_else(|e| e.into_inner());
    tally.latencies.sort();
    let percentile = |p: f64| -> f64 {
        match tally.latencies.len() {
            0 => f64::NAN,
            n => tally.latencies[((p * n as f64).ceil() as usize).clamp(1, n) - 1].as_secs_f64() * 1e3,
        }
    };
    let ok = tally.latencies.len();
    let throughput = ok as f64 / wall.as_secs_f64();
    println!(
        "{} clients, {} requests in {:.2} s: {ok} ok, {} errors, {} lost",
        bench.clients,
        ok + tally.errors.len() + tally.lost.len(),
        wall.as_secs_f64(),
        tally.errors.len(),
        tally.lost.len()
    );
    println!("latency p50 {:.1} ms, p99 {:.1} ms; {throughput:.2} images/s", percentile(0.5), percentile(0.99));
    if let Some(error) = tally.lost.first() {
        println!("first lost request: {error}");
    }
    let mib: Vec<f64> = rss.iter().map(|&kib| kib as f64 / 1024.0).collect();
    if let (Some(first), Some(last)) = (mib.first(), mib.last()) {
        let max = mib.iter().copied().fold(0.0, f64::max);
        println!("server RSS: first {first:.0} MiB, last {last:.0} MiB, max {max:.0} MiB ({} samples)", mib.len());
    }
    let summary = serde_json::json!({
        "clients": bench.clients,
        "ok": ok,
        "errors": tally.errors.len(),
        "lost": tally.lost.len(),
        "seconds": wall.as_secs_f64(),
        "p50_ms": percentile(0.5),
        "p99_ms": percentile(0.99),
        "images_per_second": throughput,
        "rss_mib": mib,
    });
    println!("{summary}");
    Ok(())
}

/// A process's resident memory in KiB (Linux `/proc`), `None` elsewhere or once it is gone.
fn resident_kib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}
