//! `hssv rig-emulator`: the water tunnel played by one process (rig::emulator).

use rig::emulator::{EmulatorConfig, serve};

/// Options of `hssv rig-emulator`; each flag overrides the config file.
#[derive(clap::Args, Debug)]
pub struct RigEmulatorArgs {
    /// An emulator TOML file (vehicle, sim, ports, rate, faults …).
    #[arg(long)]
    config: Option<String>,
    /// Address to listen on (default 127.0.0.1).
    #[arg(long)]
    host: Option<String>,
    /// RDT port (0 picks a free one; the bound ports are printed first).
    #[arg(long)]
    rdt_port: Option<u16>,
    /// Flight-computer link port (0 picks a free one).
    #[arg(long)]
    link_port: Option<u16>,
    /// HTTP port of the Net F/T configuration page `netftapi2.xml` (default 80; 0 picks a free one).
    #[arg(long)]
    http_port: Option<u16>,
    /// Port of the tunnel's conditions over Modbus/TCP (docs/rig-protocol.md; 0 picks a free
    /// one; default: not served). `[conditions]` in the config file sets the emulated tunnel.
    #[arg(long)]
    conditions_port: Option<u16>,
    /// Counts per newton of the emulated box's calibration (default the vehicle's).
    #[arg(long)]
    counts_per_force: Option<f64>,
    /// Counts per newton-metre of the emulated box's calibration (default the vehicle's).
    #[arg(long)]
    counts_per_torque: Option<f64>,
    /// Transducer sample rate, Hz (default 1000, up to 7000 like a Net F/T).
    #[arg(long)]
    rate_hz: Option<f64>,
    /// Seed of the physics noise and the faults.
    #[arg(long)]
    seed: Option<u64>,
    /// Records per datagram in buffered mode.
    #[arg(long)]
    records_per_packet: Option<usize>,
    /// Play a flight computer running this controller (preset or JSON file).
    #[arg(long)]
    fc_controller: Option<String>,
    /// Exit by itself after this many seconds.
    #[arg(long)]
    exit_after_s: Option<f64>,
    /// Drop this % of RDT datagrams.
    #[arg(long)]
    loss_pct: Option<f64>,
    /// Delay every datagram sent by this many ms.
    #[arg(long)]
    delay_ms: Option<f64>,
    /// Add a uniform random 0..N ms delay to every datagram sent.
    #[arg(long)]
    jitter_ms: Option<f64>,
    /// Stop the RDT stream for good after this many seconds of streaming.
    #[arg(long)]
    stall_after_s: Option<f64>,
    /// Pin the counts at i32::MAX after this many seconds of streaming.
    #[arg(long)]
    saturate_after_s: Option<f64>,
    /// Report a bad status word after this many seconds of streaming.
    #[arg(long)]
    bad_status_after_s: Option<f64>,
    /// Damage this % of link status packets (bad CRC-32).
    #[arg(long)]
    corrupt_pct: Option<f64>,
    /// Send this % of RDT datagrams after the next one.
    #[arg(long)]
    reorder_pct: Option<f64>,
    /// Drop every RDT datagram for `--loss-burst-ms` from this many seconds of streaming on.
    #[arg(long)]
    loss_burst_after_s: Option<f64>,
    /// Length of the loss burst, ms (default 200).
    #[arg(long)]
    loss_burst_ms: Option<f64>,
    /// Stop sending link STATUS after this many seconds of streaming.
    #[arg(long)]
    link_loss_after_s: Option<f64>,
    /// Damage every link STATUS (bad CRC-32) after this many seconds of streaming.
    #[arg(long)]
    corrupt_after_s: Option<f64>,
    /// Loss, delay, jitter, reordering and corruption start after this many seconds of streaming.
    #[arg(long)]
    faults_after_s: Option<f64>,
    /// Add `--overload-n` newtons (sensor z) to the counts after this many seconds of streaming.
    #[arg(long)]
    overload_after_s: Option<f64>,
    /// The overload's force, N (default 1000).
    #[arg(long)]
    overload_n: Option<f64>,
    /// Shift the tare: add `--bias-step-n` newtons (sensor x) after this many seconds of streaming.
    #[arg(long)]
    bias_step_after_s: Option<f64>,
    /// The bias step's force, N (default 2).
    #[arg(long)]
    bias_step_n: Option<f64>,
    /// Report these flight-computer status bits after `--fc-status-after-s`: names joined by
    /// commas (servo_fault, gust_fault, controller_fault, estop) or a number like 0x02.
    #[arg(long)]
    fc_status: Option<String>,
    /// When the `--fc-status` bits appear, s of streaming.
    #[arg(long)]
    fc_status_after_s: Option<f64>,
    /// Extra delay on the force stream alone (every RDT datagram), ms.
    #[arg(long)]
    force_delay_ms: Option<f64>,
    /// The force stream's extra delay grows by this many ms per second (from `--faults-after-s`
    /// or the first datagram).
    #[arg(long)]
    force_delay_ramp_ms_per_s: Option<f64>,
    /// Extra delay on the link's status direction alone (every STATUS), ms.
    #[arg(long)]
    status_delay_ms: Option<f64>,
    /// Extra delay on the link's command direction alone (runner packets take effect later), ms.
    #[arg(long)]
    command_delay_ms: Option<f64>,
    /// The measured cavitator position in STATUS becomes `--bad-position-rad` (default NaN)
    /// after this many seconds of streaming.
    #[arg(long)]
    bad_position_after_s: Option<f64>,
    /// The bad measured position, rad.
    #[arg(long)]
    bad_position_rad: Option<f64>,
    /// Send every record with `ft_sequence` 0 (a box or relay that leaves the sample counter
    /// unset): the runner watches the loop delay from the physics alone.
    #[arg(long)]
    frozen_ft_sequence: bool,
    /// The flight computer's watchdog, ms (default 100; reported in STATUS).
    #[arg(long)]
    watchdog_ms: Option<u64>,
    /// Tunnel speed reported in STATUS, m/s (default the vehicle's).
    #[arg(long)]
    tunnel_speed_m_s: Option<f64>,
    /// Print each change of servo and gust command (and the watchdog) on stdout.
    #[arg(long)]
    log_commands: bool,
    /// Run the emulator's thread with SCHED_FIFO where allowed.
    #[arg(long)]
    realtime: bool,
}

/// `--fc-status`: names joined by commas, or a number (decimal or 0x hex).
fn fc_status_bits(s: &str) -> model::Result<u32> {
    use rig::link::fc_status::*;
    let bad = || {
        model::error::config_err(format!(
            "--fc-status must be servo_fault, gust_fault, controller_fault, estop (joined by commas) or a number like 0x02, got '{s}'"
        ))
    };
    if let Some(hex) = s.strip_prefix("0x") {
        return u32::from_str_radix(hex, 16).map_err(|_| bad());
    }
    if let Ok(n) = s.parse() {
        return Ok(n);
    }
    s.split(',').try_fold(0, |acc, name| {
        Ok(acc
            | match name.trim() {
                "servo_fault" => SERVO_FAULT,
                "gust_fault" => GUST_FAULT,
                "controller_fault" => CONTROLLER_FAULT,
                "estop" => ESTOP,
                _ => return Err(bad()),
            })
    })
}

/// Runs the emulator until `--exit-after-s` or until killed; returns its figures as text.
pub fn run(a: RigEmulatorArgs) -> model::Result<String> {
    let mut c = match &a.config {
        Some(path) => EmulatorConfig::load(path)?,
        None => EmulatorConfig::default(),
    };
    let f = &mut c.faults;
    macro_rules! set {
        ($($dst:expr => $src:expr),* $(,)?) => { $( if let Some(v) = $src { $dst = v; } )* };
    }
    set!(f.loss_pct => a.loss_pct, f.delay_ms => a.delay_ms, f.jitter_ms => a.jitter_ms,
         f.corrupt_pct => a.corrupt_pct, f.reorder_pct => a.reorder_pct,
         f.force_delay_ms => a.force_delay_ms, f.force_delay_ramp_ms_per_s => a.force_delay_ramp_ms_per_s,
         f.status_delay_ms => a.status_delay_ms, f.command_delay_ms => a.command_delay_ms);
    for (dst, src) in [
        (&mut f.stall_after_s, a.stall_after_s),
        (&mut f.saturate_after_s, a.saturate_after_s),
        (&mut f.bad_status_after_s, a.bad_status_after_s),
        (&mut f.loss_burst_after_s, a.loss_burst_after_s),
        (&mut f.loss_burst_ms, a.loss_burst_ms),
        (&mut f.link_loss_after_s, a.link_loss_after_s),
        (&mut f.corrupt_after_s, a.corrupt_after_s),
        (&mut f.faults_after_s, a.faults_after_s),
        (&mut f.overload_after_s, a.overload_after_s),
        (&mut f.overload_n, a.overload_n),
        (&mut f.bias_step_after_s, a.bias_step_after_s),
        (&mut f.bias_step_n, a.bias_step_n),
        (&mut f.fc_status_after_s, a.fc_status_after_s),
        (&mut f.bad_position_after_s, a.bad_position_after_s),
        (&mut f.bad_position_rad, a.bad_position_rad),
        (&mut c.tunnel_speed_m_s, a.tunnel_speed_m_s),
        (&mut c.counts_per_force, a.counts_per_force),
        (&mut c.counts_per_torque, a.counts_per_torque),
    ] {
        if src.is_some() {
            *dst = src;
        }
    }
    if let Some(bits) = &a.fc_status {
        f.fc_status_bits = Some(fc_status_bits(bits)?);
    }
    set!(c.watchdog_ms => a.watchdog_ms);
    set!(c.rdt_port => a.rdt_port, c.link_port => a.link_port, c.rate_hz => a.rate_hz,
         c.seed => a.seed, c.records_per_packet => a.records_per_packet);
    f.frozen_ft_sequence |= a.frozen_ft_sequence;
    c.log_commands |= a.log_commands;
    c.realtime |= a.realtime;
    if a.conditions_port.is_some() {
        c.conditions_port = a.conditions_port;
    }
    if a.http_port.is_some() {
        c.http_port = a.http_port;
    }
    if let Some(h) = a.host {
        c.host = h;
    }
    if a.fc_controller.is_some() {
        c.fc_controller = a.fc_controller;
    }
    if a.exit_after_s.is_some() {
        c.exit_after_s = a.exit_after_s;
    }
    let s = serve(&c, &mut std::io::stdout())?;
    Ok(format!(
        "rig-emulator: {:.1} s, {} samples ({:.1} Hz), {} records in {} datagrams, {} link packets, \
         {} dropped, {} reordered, {} corrupted, {} late wake-ups (max {} samples at once)",
        s.elapsed_s,
        s.steps,
        s.rate_hz(),
        s.records,
        s.outbox.rdt_datagrams,
        s.outbox.link_packets,
        s.outbox.dropped,
        s.outbox.reordered,
        s.outbox.corrupted,
        s.late_wakeups,
        s.max_batch
    ))
}
