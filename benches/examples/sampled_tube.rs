//! One sampled-data tube (issue 26's "one period" figure), timed in this process:
//! `cargo run --release -p auv-benches --example sampled_tube -- SCENARIO PERIOD [DURATION]`
//! (DURATION overrides the scenario's, and its settle time becomes half of it). Prints the
//! wall time, rounds, steps and the proved bound, so a change can be checked to leave the
//! proof's numbers alone while it changes the time.
use verify::certify::{ParameterBox, sampled_data_tube};

fn main() {
    let mut a = std::env::args().skip(1);
    let file = a.next().expect("SCENARIO");
    let period: f64 = a.next().map_or(0.002, |x| x.parse().expect("PERIOD"));
    let text = std::fs::read_to_string(&file).expect("readable scenario");
    let text = match a.next() {
        Some(d) => {
            let d: f64 = d.parse().expect("DURATION");
            let mut t: toml::Table = text.parse().expect("TOML");
            t.insert("duration".into(), toml::Value::Float(d));
            if let Some(m) = t.get_mut("metrics").and_then(|m| m.as_table_mut()) {
                m.insert("settle_time".into(), toml::Value::Float(d / 2.0));
            }
            toml::to_string(&t).expect("TOML")
        }
        None => text,
    };
    let s = sim::Scenario::from_str(&text, &file).expect("scenario");
    let pbox = ParameterBox::relative(&s, &[], 0.0).expect("box");
    let clock = std::time::Instant::now();
    let t = sampled_data_tube(&s, &pbox, period).expect("tube");
    println!(
        "{file} at {period} s: {:.3} s wall, {} rounds, {} steps, {}: {:?} m",
        clock.elapsed().as_secs_f64(),
        t.rounds,
        t.steps,
        t.status,
        t.position_error_bound
    );
}
