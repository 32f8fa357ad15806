//! latency-hist: reports and plots of spfc's HdrHistogram latency logs (not built yet).
fn main() {
    eprintln!("latency-hist: not implemented yet");
    std::process::exit(1);
}
