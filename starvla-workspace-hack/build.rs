// Empty: a build script makes cargo resolve the [build-dependencies] list, which unifies the
// features of what build scripts and proc-macros use.
fn main() {}
