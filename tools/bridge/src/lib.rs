//! spfc-bridge: the lab's ROS 2 face. A ROS 2 node on rmw_zenoh (Jazzy and newer) that
//! publishes what the lab station hears (each robot's mocap pose and odometry, `/tf`, the
//! formation's status, the current plan's path), takes `/goal_pose` and the Trigger services
//! `/formation/stop` and `/formation/resume`, and acts through the station's key; and a
//! Foxglove WebSocket server with the channels of the MCAP recordings. Its own binary on the
//! lab PC: `spfc` (the robot's executive) never links Zenoh or an async runtime.

pub mod cdr;
pub mod config;
pub mod foxglove;
pub mod node;
pub mod rmw;
pub mod status;
