//! The Server-Sent Events the page reads (the `text/event-stream` format of the HTML
//! standard): one `run` event naming the server's run, then messages whose data is a JSON
//! array of rows `[seq, time, in1, ..., in8]`, oldest first. Numbers are written in Rust's
//! shortest form that reads back to the same `f64`, so the page holds the exact values.

use std::fmt::Write as _;

use crate::Sample;

/// The headers of the event stream's response.
pub const RESPONSE_HEAD: &str =
    "HTTP/1.1 200 OK\r\nContent-Type: text/event-stream\r\nCache-Control: no-store\r\nConnection: close\r\nX-Content-Type-Options: nosniff\r\n\r\n";

/// The first event: which run of the server this stream belongs to (a page that sees another
/// run reloads, to show that run's labels), and how soon to reconnect after a drop (ms).
pub fn run_event(run: u64) -> String {
    format!("retry: 1000\nevent: run\ndata: {{\"run\":{run}}}\n\n")
}

/// One message carrying `rows`, each a sample with its sequence number.
pub fn samples_event(rows: impl IntoIterator<Item = (u64, Sample)>) -> String {
    let mut text = String::from("data: [");
    for (i, (seq, sample)) in rows.into_iter().enumerate() {
        if i > 0 {
            text.push(',');
        }
        let _ = write!(text, "[{seq},{:?}", sample.time);
        for value in sample.values {
            let _ = write!(text, ",{value:?}");
        }
        text.push(']');
    }
    text.push_str("]\n\n");
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_are_json_that_reads_back_to_the_same_numbers() {
        let a = Sample {
            time: 0.1 + 0.2,
            values: [1.3, -0.0, 1e-7, 2.5e300, 1.0 / 3.0, 0.0, 4.0, -1.75],
        };
        let b = Sample {
            time: 15.0,
            values: [7.0; 8],
        };
        let text = samples_event([(41, a), (42, b)]);
        let data = text
            .strip_prefix("data: ")
            .and_then(|t| t.strip_suffix("\n\n"))
            .expect("one data line");
        // JSON, as serde_json reads it; the numbers read back exactly by `str::parse` (which
        // rounds correctly; serde_json's default float parsing may be an ulp off).
        serde_json::from_str::<Vec<Vec<serde_json::Value>>>(data).unwrap();
        let inner = data
            .strip_prefix("[[")
            .and_then(|d| d.strip_suffix("]]"))
            .unwrap();
        let rows: Vec<Vec<f64>> = inner
            .split("],[")
            .map(|row| row.split(',').map(|x| x.parse().unwrap()).collect())
            .collect();
        let mut expected_a = vec![41.0, a.time];
        expected_a.extend(a.values);
        assert_eq!(
            rows,
            vec![expected_a, [vec![42.0, 15.0], vec![7.0; 8]].concat()]
        );
        assert!(rows[0][3].is_sign_negative(), "-0.0 keeps its sign");
    }

    #[test]
    fn the_run_event_names_the_run() {
        assert_eq!(
            run_event(7),
            "retry: 1000\nevent: run\ndata: {\"run\":7}\n\n"
        );
    }
}
