//! The deployed loop: `vlpr-daemon --policy P --anatomy A [--state perception|ground-truth]`.
fn main() -> anyhow::Result<()> {
    vlpr_robot::daemon::cli_main(std::env::args().skip(1).collect())
}
