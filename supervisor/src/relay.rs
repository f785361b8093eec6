//! `supervisor relay`: a TCP relay that adds a fixed one-way delay to what it forwards,
//! in both directions. It stands in for a slower network where the kernel has no netem
//! qdisc (as on the machine of BENCHMARKS.md): the loop over Zenoh goes through it when
//! the controller is pointed at it (`controller --connect RELAY_S --plant RELAY_P`).
//! Bytes keep their order; each chunk read is written `delay` after it was read.

use std::io::{Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::Arc;
use std::time::{Duration, Instant};

use clap::Args;
use common::config::ConfigError;
use common::error::Error;
use common::os::bus::net::parse_locator;

/// `supervisor relay` flags.
#[derive(Debug, Clone, Args)]
pub struct RelayArgs {
    /// LISTEN=UPSTREAM, both tcp/IP:PORT: accept on LISTEN, forward to UPSTREAM (repeat
    /// for each address, e.g. the supervisor's and the plant's)
    #[arg(long = "route", value_name = "LISTEN=UPSTREAM", required = true)]
    pub routes: Vec<String>,
    /// Added one-way delay, each direction [ms]
    #[arg(long, default_value_t = 0.0)]
    pub delay_ms: f64,
}

/// The routes, checked.
fn routes(args: &RelayArgs) -> Result<Vec<(SocketAddr, SocketAddr)>, ConfigError> {
    args.routes
        .iter()
        .map(|r| {
            let bad = || ConfigError {
                field: "--route".into(),
                value: r.clone(),
                accepted: "LISTEN=UPSTREAM, both tcp/IP:PORT".into(),
            };
            let (l, u) = r.split_once('=').ok_or_else(bad)?;
            Ok((parse_locator("--route", l).map_err(|_| bad())?, parse_locator("--route", u).map_err(|_| bad())?))
        })
        .collect()
}

/// Runs the relay until SIGINT / SIGTERM.
pub fn run(args: &RelayArgs) -> Result<(), Error> {
    if !(args.delay_ms.is_finite() && (0.0..=10_000.0).contains(&args.delay_ms)) {
        return Err(ConfigError {
            field: "--delay-ms".into(),
            value: args.delay_ms.to_string(),
            accepted: "a delay in 0..=10000 [ms]".into(),
        }
        .into());
    }
    let delay = Duration::from_secs_f64(args.delay_ms / 1e3);
    let routes = routes(args)?;
    // Every address is bound before anything is forwarded: a busy one is refused alone.
    let listeners = routes
        .iter()
        .map(|(l, u)| {
            TcpListener::bind(l).map(|t| (t, *u)).map_err(|e| {
                Error::from(ConfigError {
                    field: "--route".into(),
                    value: format!("tcp/{l}"),
                    accepted: format!("an address of this host with a free port ({e})"),
                })
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst))
            .map_err(|e| Error::Internal(format!("signal handler: {e}")))?;
    }
    for ((l, u), (listener, upstream)) in routes.iter().zip(listeners) {
        eprintln!("relay: tcp/{l} -> tcp/{u}, {} ms each way", args.delay_ms);
        std::thread::spawn(move || accept(listener, upstream, delay));
    }
    while !stop.load(Ordering::SeqCst) {
        std::thread::sleep(Duration::from_millis(50));
    }
    Ok(())
}

/// Accepts connections on `listener`, each forwarded to `upstream` through two pumps.
fn accept(listener: TcpListener, upstream: SocketAddr, delay: Duration) {
    for down in listener.incoming().flatten() {
        let Ok(up) = TcpStream::connect(upstream) else {
            let _ = down.shutdown(Shutdown::Both);
            continue;
        };
        for s in [&down, &up] {
            let _ = s.set_nodelay(true);
        }
        let (Ok(down2), Ok(up2)) = (down.try_clone(), up.try_clone()) else { continue };
        pump(down, up, delay);
        pump(up2, down2, delay);
    }
}

/// Forwards `from` to `to`, each chunk `delay` after it was read (a reader thread and a
/// writer thread, so reading never waits for the delay).
fn pump(mut from: TcpStream, mut to: TcpStream, delay: Duration) {
    let (tx, rx) = mpsc::channel::<(Instant, Vec<u8>)>();
    std::thread::spawn(move || {
        let mut buf = vec![0u8; 64 * 1024];
        while let Ok(n) = from.read(&mut buf) {
            if n == 0 || tx.send((Instant::now() + delay, buf[..n].to_vec())).is_err() {
                break;
            }
        }
    });
    std::thread::spawn(move || {
        for (due, bytes) in rx {
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            }
            if to.write_all(&bytes).is_err() {
                break;
            }
        }
        let _ = to.shutdown(Shutdown::Write);
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn routes_are_two_locators() {
        let args = |r: &str| RelayArgs { routes: vec![r.into()], delay_ms: 1.0 };
        let ok = routes(&args("tcp/127.0.0.1:1=tcp/10.0.0.1:7447")).unwrap();
        assert_eq!(ok, vec![("127.0.0.1:1".parse().unwrap(), "10.0.0.1:7447".parse().unwrap())]);
        for bad in ["tcp/127.0.0.1:1", "tcp/127.0.0.1:1=", "127.0.0.1:1=tcp/127.0.0.1:2", "a=b"] {
            assert_eq!(routes(&args(bad)).unwrap_err().value, bad);
        }
    }

    /// What goes in comes out, in order, no sooner than the delay after it went in.
    #[test]
    fn it_forwards_in_order_after_the_delay() {
        let echo = TcpListener::bind("127.0.0.1:0").unwrap();
        let upstream = echo.local_addr().unwrap();
        std::thread::spawn(move || {
            let (mut s, _) = echo.accept().unwrap();
            let mut buf = [0u8; 1024];
            while let Ok(n) = s.read(&mut buf) {
                if n == 0 || s.write_all(&buf[..n]).is_err() {
                    break;
                }
            }
        });
        let relay = TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = relay.local_addr().unwrap();
        let delay = Duration::from_millis(20);
        std::thread::spawn(move || accept(relay, upstream, delay));
        let mut c = TcpStream::connect(addr).unwrap();
        let sent = Instant::now();
        let msg: Vec<u8> = (0..=255u8).cycle().take(10_000).collect();
        c.write_all(&msg).unwrap();
        let mut back = vec![0u8; msg.len()];
        c.read_exact(&mut back).unwrap();
        assert!(sent.elapsed() >= 2 * delay, "both ways delayed: {:?}", sent.elapsed());
        assert_eq!(back, msg);
    }
}
