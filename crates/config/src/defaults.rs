//! Every default of the agent file, once. Where the control core has the same parameter,
//! the default is the core's (`MpcParams`, `ControllerSettings`, `StallSettings`), so the two
//! cannot disagree; every one is documented in docs/reference/agent-file.md.

use crate::schema::*;
use spfc_core::control::ControllerSettings;
use spfc_core::control::stall::StallSettings;
use spfc_core::mpc::MpcParams;

fn controller() -> ControllerSettings {
    ControllerSettings::new(MpcParams::default())
}

pub(crate) fn d_model() -> Model {
    Model::Create2
}
pub(crate) fn d_mode() -> OiModeSetting {
    OiModeSetting::Safe
}
pub(crate) fn d_server() -> String {
    "127.0.0.1:1510".into()
}
pub(crate) fn d_group() -> String {
    "auto".into()
}
pub(crate) fn d_iface() -> String {
    "auto".into()
}
pub(crate) fn d_up() -> UpAxis {
    UpAxis::Y
}
pub(crate) fn d_stall_after() -> f64 {
    StallSettings::default().after
}
pub(crate) fn d_max_latency() -> f64 {
    0.1
}
pub(crate) fn d_jump() -> f64 {
    spfc_hal::natnet::ClientSettings::default().max_jump_m
}
pub(crate) fn d_read_timeout_ms() -> f64 {
    0.1
}
pub(crate) fn d_connect_timeout() -> f64 {
    spfc_hal::natnet::ClientSettings::default()
        .connect_timeout
        .as_secs_f64()
}
pub(crate) fn d_period() -> f64 {
    MpcParams::default().period
}
pub(crate) fn d_np() -> usize {
    MpcParams::default().np
}
pub(crate) fn d_ds() -> f64 {
    MpcParams::default().ds
}
pub(crate) fn d_w_ey() -> f64 {
    MpcParams::default().w_ey
}
pub(crate) fn d_w_epsi() -> f64 {
    MpcParams::default().w_epsi
}
pub(crate) fn d_w_sdot() -> f64 {
    MpcParams::default().w_sdot
}
pub(crate) fn d_w_du() -> f64 {
    MpcParams::default().w_du
}
pub(crate) fn d_v_min() -> f64 {
    MpcParams::default().v_min
}
pub(crate) fn d_v_max() -> f64 {
    MpcParams::default().v_max
}
pub(crate) fn d_w_min() -> f64 {
    MpcParams::default().w_min
}
pub(crate) fn d_w_max() -> f64 {
    MpcParams::default().w_max
}
pub(crate) fn d_sdot() -> f64 {
    0.2
}
pub(crate) fn d_act_delay() -> f64 {
    controller().actuation_delay
}
pub(crate) fn d_bias_distance() -> f64 {
    controller().bias.distance
}
pub(crate) fn d_pose_wait() -> f64 {
    0.003
}
pub(crate) fn d_true() -> bool {
    true
}
pub(crate) fn d_pose_timeout() -> f64 {
    controller().pose_timeout
}
pub(crate) fn d_latch() -> f64 {
    0.2
}
pub(crate) fn d_v_cap() -> f64 {
    controller().v_cap
}
pub(crate) fn d_w_cap() -> f64 {
    controller().w_cap
}
pub(crate) fn d_fallbacks() -> u32 {
    controller().max_fallback_steps
}
pub(crate) fn d_source() -> String {
    "dubins".into()
}
pub(crate) fn d_log_dir() -> String {
    "logs".into()
}
pub(crate) fn d_summary() -> f64 {
    5.0
}
pub(crate) fn d_mocap() -> MocapSection {
    toml::from_str("").expect("mocap defaults")
}
pub(crate) fn d_controller() -> ControllerSection {
    toml::from_str("").expect("controller defaults")
}
pub(crate) fn d_safety() -> SafetySection {
    toml::from_str("").expect("safety defaults")
}
pub(crate) fn d_log() -> LogSection {
    toml::from_str("").expect("log defaults")
}
