//! Emulated creates (not built yet).

use crate::world::World;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::thread::JoinHandle;

#[derive(clap::Args, Debug)]
pub struct Args {}

pub fn spawn(
    _args: &Args,
    _world: Arc<World>,
    _stop: Arc<AtomicBool>,
) -> std::io::Result<Vec<JoinHandle<()>>> {
    Ok(Vec::new())
}
