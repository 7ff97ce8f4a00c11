//! The suite schedule (`[schedule] cron`): a task that watches the server's [`Clock`] and
//! starts the configured suite (trigger `schedule`) when a scheduled minute has passed.
//! Several scheduled minutes passed at once (a server that was busy or a clock advanced
//! far) start it once. A test clock that is *set* jumps: the minutes it skips do not fire;
//! one that is *advanced* passes them. On the system clock the task sleeps until the next
//! scheduled minute (at most a minute at a time, so a changed system time is noticed).

use crate::App;
use crate::clock::Clock;
use crate::cron::Cron;
use std::time::Duration;

/// Longest sleep on the system clock.
const MAX_SLEEP: Duration = Duration::from_secs(60);

/// The latest scheduled minute in (`after`, `now`], if any.
pub fn due(cron: &Cron, after: i64, now: i64) -> Option<i64> {
    let mut at = cron.next_after(after).filter(|t| *t <= now)?;
    // Bounded: a clock advanced by years fires once, for the latest minute.
    for _ in 0..100_000 {
        match cron.next_after(at) {
            Some(t) if t <= now => at = t,
            _ => break,
        }
    }
    Some(at)
}

/// Starts the schedule task when the configuration has one.
pub fn spawn(app: App) -> Option<tokio::task::JoinHandle<()>> {
    let cron = app.config.schedule.as_ref()?.cron().ok()?;
    Some(tokio::spawn(run(app, cron)))
}

async fn wait(
    clock: &Clock,
    rx: &mut Option<tokio::sync::watch::Receiver<crate::clock::Reading>>,
    next: Option<i64>,
) -> bool {
    match rx {
        Some(rx) => rx.changed().await.is_ok(),
        None => {
            let ms = next.map_or(MAX_SLEEP.as_millis() as i64, |t| t - clock.now_ms()).max(1) as u64;
            tokio::time::sleep(Duration::from_millis(ms).min(MAX_SLEEP)).await;
            true
        }
    }
}

async fn run(app: App, cron: Cron) {
    let clock = app.clock.clone();
    let mut rx = clock.watch();
    let mut last = clock.read();
    loop {
        let now = clock.read();
        if now.jumps != last.jumps {
            last = now;
        } else if let Some(at) = due(&cron, last.now_ms, now.now_ms) {
            last = now;
            match crate::suite::start(&app, "schedule", Some(at)).await {
                Ok(id) => eprintln!("hssv serve: schedule '{}': suite run {id} started", cron.text()),
                Err(e) => eprintln!("hssv serve: schedule '{}': not started: {}", cron.text(), e.message),
            }
        }
        clock.mark_seen(now);
        if !wait(&clock, &mut rx, cron.next_after(last.now_ms)).await {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cron::date_ms;

    #[test]
    fn passing_several_scheduled_minutes_fires_once_for_the_latest() {
        let c = Cron::parse("0 2 * * *").unwrap();
        let before = date_ms(2026, 12, 15, 1, 59);
        assert_eq!(due(&c, before, date_ms(2026, 12, 15, 1, 59) + 59_000), None, "not yet");
        assert_eq!(due(&c, before, date_ms(2026, 12, 15, 2, 0)), Some(date_ms(2026, 12, 15, 2, 0)));
        assert_eq!(due(&c, before, date_ms(2026, 12, 18, 3, 0)), Some(date_ms(2026, 12, 18, 2, 0)));
        assert_eq!(due(&c, date_ms(2026, 12, 15, 2, 0), date_ms(2026, 12, 15, 2, 30)), None, "fired already");
    }
}
