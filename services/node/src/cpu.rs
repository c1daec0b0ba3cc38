//! The CPU time this process used, for the figures a node reports of itself (the CPU per
//! node-iteration of `diffusion node` and `diffusion run`) and the benchmarks that compare
//! them: read from `/proc/self/stat`, so no `unsafe` and no extra crate; `None` where there is
//! no procfs.

use std::time::Duration;

/// The kernel reports process times in USER_HZ ticks, 100 per second on Linux whatever the
/// scheduler's own frequency: 10 ms resolution, so measure runs of seconds.
const TICK: Duration = Duration::from_millis(10);

/// User plus system CPU time of this process, all its threads, since it started.
pub fn process_cpu_time() -> Option<Duration> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    parse_stat(&stat)
}

/// `utime + stime` of a `/proc/<pid>/stat` line: fields 14 and 15, counted after the command
/// name, which is in parentheses and may hold spaces and parentheses itself.
fn parse_stat(stat: &str) -> Option<Duration> {
    let (_, rest) = stat.rsplit_once(')')?;
    let mut fields = rest.split_whitespace().skip(11);
    let utime: u32 = fields.next()?.parse().ok()?;
    let stime: u32 = fields.next()?.parse().ok()?;
    Some(TICK * utime.saturating_add(stime))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_utime_and_stime_after_the_name() {
        let line = "4242 (diff (usion) x) S 1 4242 4242 0 -1 4194560 1000 0 0 0 \
                    250 37 0 0 20 0 9 0 100 1000000 500 18446744073709551615";
        assert_eq!(parse_stat(line), Some(Duration::from_millis(2870)));
        assert_eq!(parse_stat("garbage"), None);
        assert_eq!(parse_stat("1 (x) S 1 2"), None);
    }

    #[test]
    fn this_process_has_used_some() {
        if std::path::Path::new("/proc/self/stat").exists() {
            assert!(process_cpu_time().is_some());
        }
    }
}
