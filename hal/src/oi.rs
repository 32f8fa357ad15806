//! iRobot Create Open Interface: wire format, stream decoder, serial driver.
