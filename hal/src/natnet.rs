//! OptiTrack NatNet: wire format and UDP client.
