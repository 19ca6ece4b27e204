//! The brick codec (issue #3, not yet built): ZFP compression of 3-D float32 bricks with the
//! positions of NaN and ±Inf carried exactly beside the stream, in a self-describing payload.
//!
//! It knows bricks only as arrays with a shape; it must not know files, levels or sockets.
