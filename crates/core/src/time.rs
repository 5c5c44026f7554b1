//! Calendar arithmetic on timestamps (µs since the Unix epoch, UTC). Pure: no clock is read.

/// The proleptic-Gregorian (year, month, day) of a day count since 1970-01-01
/// (H. Hinnant's `civil_from_days`).
pub fn civil_from_days(days: i64) -> (i64, u32, u32) {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let month = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (yoe + era * 400 + i64::from(month <= 2), month, day)
}

/// `yyyy-mm-dd` of a timestamp.
pub fn utc_date(timestamp_us: i64) -> String {
    let (y, m, d) = civil_from_days(timestamp_us.div_euclid(86_400_000_000));
    format!("{y:04}-{m:02}-{d:02}")
}

/// `yyyy-mm-ddThh:mm:ss.ffffffZ` (RFC 3339, microseconds) of a timestamp.
pub fn rfc3339_micros(timestamp_us: i64) -> String {
    let secs = timestamp_us.div_euclid(1_000_000);
    let micros = timestamp_us.rem_euclid(1_000_000);
    let sod = secs.rem_euclid(86_400);
    format!(
        "{}T{:02}:{:02}:{:02}.{micros:06}Z",
        utc_date(timestamp_us),
        sod / 3600,
        sod % 3600 / 60,
        sod % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dates_match_known_days() {
        assert_eq!(utc_date(0), "1970-01-01");
        assert_eq!(utc_date(-1), "1969-12-31");
        assert_eq!(utc_date(1_600_000_000_000_000), "2020-09-13");
        assert_eq!(utc_date(951_782_400_000_000), "2000-02-29"); // leap day
        assert_eq!(utc_date(4_107_542_400_000_000), "2100-03-01"); // 2100 is not a leap year
        assert_eq!(rfc3339_micros(1_600_000_000_123_456), "2020-09-13T12:26:40.123456Z");
        assert_eq!(rfc3339_micros(-1), "1969-12-31T23:59:59.999999Z");
        assert_eq!(rfc3339_micros(951_782_400_000_001), "2000-02-29T00:00:00.000001Z");
        assert_eq!(rfc3339_micros(1_767_225_600_000_000), "2026-01-01T00:00:00.000000Z");
    }
}
