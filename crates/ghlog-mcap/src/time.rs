//! Log times (nanoseconds since the Unix epoch, UTC) as people read and type them: RFC 3339
//! for display, and [`TimeBound`] for the time options of every command (`--start`, `--end`):
//! what `ghlog info` prints, and what people type.

/// Days since 1970-01-01 to a (year, month, day) in the proleptic Gregorian calendar (Howard
/// Hinnant's `civil_from_days`).
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let y = yoe + era * 400 + i64::from(m <= 2);
    (y, m, d)
}

/// (year, month, day) to days since 1970-01-01 (Hinnant's `days_from_civil`).
fn days_from_civil(y: i64, m: u32, d: u32) -> i64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y.rem_euclid(400);
    let mp = i64::from((m + 9) % 12);
    let doy = (153 * mp + 2) / 5 + i64::from(d) - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// A bound of a time selection.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TimeBound {
    /// Seconds after the first message of the logs.
    Relative(f64),
    /// Seconds before the last message of the logs.
    FromEnd(f64),
    /// Nanoseconds of log time.
    Absolute(u64),
}

impl TimeBound {
    /// Parses what people type and what `ghlog info` prints:
    ///
    /// - an offset from the log's start: `12.5`, `12.5s`, `1500ms`, `250us`, `2min`, `1h`;
    /// - an offset back from its end: `-1s`, `-500ms`, `-2`;
    /// - a log time: epoch seconds `1700000001.5` (a number of 10 digits or more before any
    ///   fraction: no log lasts 30 years), nanoseconds `1700000000000000000` (13 digits or
    ///   more) or `1700000000000000000ns`, or RFC 3339 `2023-11-14T22:13:21Z` (fractions of a
    ///   second and `+01:00` offsets too).
    pub fn parse(s: &str) -> Result<Self, String> {
        let s = s.trim();
        let bad = || {
            format!(
                "`{s}` is not a time: seconds from the log start (`12.5`, `1500ms`), back from \
                 its end (`-1s`), epoch seconds (`1700000001.5`), nanoseconds \
                 (`1700000000000000000ns`) or RFC 3339 (`2023-11-14T22:13:21Z`)"
            )
        };
        if s.contains('T') && s.contains('-') && !s.starts_with('-') {
            return parse_rfc3339(s).map(TimeBound::Absolute).ok_or_else(bad);
        }
        if let Some(ns) = s.strip_suffix("ns") {
            return ns
                .trim()
                .parse()
                .map(TimeBound::Absolute)
                .map_err(|_| bad());
        }
        let (negative, body) = match s.strip_prefix('-') {
            Some(rest) => (true, rest.trim()),
            None => (false, s),
        };
        let units: [(&str, f64); 6] = [
            ("ms", 1e-3),
            ("us", 1e-6),
            ("min", 60.0),
            ("s", 1.0),
            ("m", 60.0),
            ("h", 3600.0),
        ];
        let (number, scale, unit) = units
            .iter()
            .find_map(|(u, k)| body.strip_suffix(u).map(|n| (n.trim(), *k, true)))
            .unwrap_or((body, 1.0, false));
        if number.is_empty() || !number.bytes().all(|b| b.is_ascii_digit() || b == b'.') {
            return Err(bad());
        }
        let digits = number.split('.').next().unwrap_or("").len();
        if !negative
            && (!unit || scale == 1.0)
            && number.bytes().all(|b| b.is_ascii_digit())
            && digits >= 13
        {
            return number.parse().map(TimeBound::Absolute).map_err(|_| bad());
        }
        let v: f64 = number.parse().map_err(|_| bad())?;
        if !v.is_finite() {
            return Err(bad());
        }
        if !negative && !unit && digits >= 10 {
            return Ok(TimeBound::Absolute((v * 1e9).round() as u64));
        }
        let secs = v * scale;
        Ok(if negative {
            TimeBound::FromEnd(secs)
        } else {
            TimeBound::Relative(secs)
        })
    }

    /// The log time of the bound for logs spanning `start` to `end` (`end` is asked for only
    /// by a bound from the end).
    pub fn resolve<E>(self, start: u64, end: impl FnOnce() -> Result<u64, E>) -> Result<u64, E> {
        Ok(match self {
            TimeBound::Absolute(ns) => ns,
            TimeBound::Relative(s) => start.saturating_add((s * 1e9).round() as u64),
            TimeBound::FromEnd(s) => end()?.saturating_sub((s * 1e9).round() as u64),
        })
    }
}

/// RFC 3339 (`2023-11-14T22:13:21Z`, `2023-11-14T23:13:21.25+01:00`; `t` and a space for `T`
/// accepted) to nanoseconds since the epoch.
pub fn parse_rfc3339(s: &str) -> Option<u64> {
    let b = s.as_bytes();
    let num = |r: std::ops::Range<usize>| -> Option<u32> {
        let t = s.get(r)?;
        (!t.is_empty() && t.bytes().all(|c| c.is_ascii_digit())).then(|| t.parse().ok())?
    };
    let at = |i: usize| b.get(i).copied();
    if b.len() < 20 || at(4) != Some(b'-') || at(7) != Some(b'-') {
        return None;
    }
    if !matches!(at(10), Some(b'T' | b't' | b' ')) || at(13) != Some(b':') || at(16) != Some(b':') {
        return None;
    }
    let (y, mo, d) = (num(0..4)?, num(5..7)?, num(8..10)?);
    let (h, mi, sec) = (num(11..13)?, num(14..16)?, num(17..19)?);
    if !(1..=12).contains(&mo) || !(1..=31).contains(&d) || h > 23 || mi > 59 || sec > 60 {
        return None;
    }
    let mut i = 19;
    let mut frac_ns: u64 = 0;
    if b.get(i) == Some(&b'.') {
        let start = i + 1;
        i = start;
        while b.get(i).is_some_and(u8::is_ascii_digit) {
            i += 1;
        }
        let digits = s.get(start..i)?;
        if digits.is_empty() {
            return None;
        }
        let mut padded: String = digits.chars().take(9).collect();
        while padded.len() < 9 {
            padded.push('0');
        }
        frac_ns = padded.parse().ok()?;
    }
    let offset_s: i64 = match s.get(i..)? {
        "Z" | "z" => 0,
        tz if tz.len() == 6 && matches!(&tz[..1], "+" | "-") && &tz[3..4] == ":" => {
            let oh = i64::from(num(i + 1..i + 3)?);
            let om = i64::from(num(i + 4..i + 6)?);
            let v = oh * 3600 + om * 60;
            if &tz[..1] == "-" {
                -v
            } else {
                v
            }
        }
        _ => return None,
    };
    let days = days_from_civil(i64::from(y), mo, d);
    let secs = days * 86_400 + i64::from(h) * 3600 + i64::from(mi) * 60 + i64::from(sec) - offset_s;
    u64::try_from(secs)
        .ok()?
        .checked_mul(1_000_000_000)?
        .checked_add(frac_ns)
}

/// A log time as RFC 3339 in UTC with nanoseconds: `2023-11-14T22:13:20.000000000Z`.
pub fn rfc3339(ns: u64) -> String {
    let secs = (ns / 1_000_000_000) as i64;
    let (days, rest) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    let (y, m, d) = civil_from_days(days);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}.{:09}Z",
        rest / 3600,
        rest % 3600 / 60,
        rest % 60,
        ns % 1_000_000_000
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_instants() {
        assert_eq!(rfc3339(0), "1970-01-01T00:00:00.000000000Z");
        // `date -u -d @1700000000`: Tue Nov 14 22:13:20 UTC 2023.
        assert_eq!(
            rfc3339(1_700_000_000_500_000_000),
            "2023-11-14T22:13:20.500000000Z"
        );
        // A leap day and the last nanosecond of a year.
        assert_eq!(
            rfc3339(951_782_400 * 1_000_000_000),
            "2000-02-29T00:00:00.000000000Z"
        );
        assert_eq!(
            rfc3339(1_704_067_199_999_999_999),
            "2023-12-31T23:59:59.999999999Z"
        );
        assert_eq!(rfc3339(u64::MAX), "2554-07-21T23:34:33.709551615Z");
    }

    #[test]
    fn rfc3339_round_trips_and_takes_offsets() {
        for ns in [
            0,
            1_700_000_000_500_000_000,
            951_782_400_000_000_001,
            u64::MAX,
        ] {
            assert_eq!(parse_rfc3339(&rfc3339(ns)), Some(ns), "{ns}");
        }
        let t = 1_700_000_001_000_000_000;
        assert_eq!(parse_rfc3339("2023-11-14T22:13:21Z"), Some(t));
        assert_eq!(parse_rfc3339("2023-11-14T23:13:21+01:00"), Some(t));
        assert_eq!(
            parse_rfc3339("2023-11-14 17:13:21.25-05:00"),
            Some(t + 250_000_000)
        );
        for bad in [
            "2023-11-14",
            "2023-13-14T22:13:21Z",
            "2023-11-14T22:13:21",
            "x023-11-14T22:13:21Z",
        ] {
            assert_eq!(parse_rfc3339(bad), None, "{bad}");
        }
    }

    #[test]
    fn time_bounds_parse_what_people_type() {
        use TimeBound::*;
        let ok = |s: &str| TimeBound::parse(s).unwrap();
        assert_eq!(ok("12.5"), Relative(12.5));
        assert_eq!(ok("3s"), Relative(3.0));
        assert_eq!(ok("1500ms"), Relative(1.5));
        assert_eq!(ok("2min"), Relative(120.0));
        assert_eq!(ok("1h"), Relative(3600.0));
        assert_eq!(ok("-1s"), FromEnd(1.0));
        assert_eq!(ok("-500ms"), FromEnd(0.5));
        assert_eq!(
            ok("1700000000000000000"),
            Absolute(1_700_000_000_000_000_000)
        );
        assert_eq!(ok("5ns"), Absolute(5));
        assert_eq!(ok("1700000001.5"), Absolute(1_700_000_001_500_000_000));
        assert_eq!(ok("1700000001"), Absolute(1_700_000_001_000_000_000));
        assert_eq!(
            ok("2023-11-14T22:13:21Z"),
            Absolute(1_700_000_001_000_000_000)
        );
        for bad in [
            "soon",
            "",
            "-",
            "1.5.5x",
            "ms",
            "2023-11-14T25:00:00Z",
            "inf",
            "1e3",
        ] {
            assert!(TimeBound::parse(bad).is_err(), "{bad}");
        }
        let end = || Ok::<u64, ()>(10_000_000_000);
        assert_eq!(Relative(1.5).resolve(1_000, end), Ok(1_500_001_000));
        assert_eq!(FromEnd(1.0).resolve(1_000, end), Ok(9_000_000_000));
        assert_eq!(Absolute(7).resolve(1_000, end), Ok(7));
    }
}
