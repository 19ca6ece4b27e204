//! The browser client's native tests, one binary: the decoder under ASan/UBSan and the library
//! under Node.

mod asan;
mod common;
mod node;
