//! Link as a freestanding program: no C runtime start files; libc only for the memcpy-family
//! symbols that compiler-builtins provides on a microcontroller.
fn main() {
    println!("cargo:rustc-link-arg-bins=-nostartfiles");
    println!("cargo:rustc-link-arg-bins=-lc");
}
