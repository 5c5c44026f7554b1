//! The README's stage-by-stage commands run as written (issue 15, "Done means"): the `sh`
//! block after "The stages also run on their own" is executed line for line by `bash -e` in an
//! empty directory, with the built `tessera` first on PATH (what `cargo install` gives).

use crate::util::{repo_root, temp_dir, tessera, wait};

/// The lines of the README's stage-by-stage block.
fn stage_block() -> String {
    let readme = std::fs::read_to_string(repo_root().join("README.md")).unwrap();
    let after = readme.split("The stages also run on their own").nth(1).expect("the stages section");
    let block = after.split("```sh\n").nth(1).expect("an sh block").split("```").next().unwrap();
    assert!(block.contains("tessera select") && block.contains("tessera labels ingest"), "{block}");
    block.to_owned()
}

#[test]
fn issue_15_readme_stage_by_stage_commands_run_as_written() {
    let dir = temp_dir("readme-stages");
    std::fs::create_dir_all(&dir).unwrap();
    let bin = tessera().get_program().to_owned();
    let bin_dir = std::path::Path::new(&bin).parent().unwrap().to_owned();
    let path = std::env::join_paths(
        std::iter::once(bin_dir).chain(std::env::split_paths(&std::env::var_os("PATH").unwrap_or_default())),
    )
    .unwrap();
    let script = format!("set -euo pipefail\n{}", stage_block());
    let child = std::process::Command::new("bash")
        .args(["-c", &script])
        .current_dir(&dir)
        .env("PATH", path)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let o = wait(child, "the README's stages");
    let (out, err) = (String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "stdout:\n{out}\nstderr:\n{err}");
    // Every stage did its part: all scenes committed before selection read them, the batch was
    // answered and recorded, and the top-up saw the ledger.
    assert!(err.contains("expected scenes committed"), "{err}");
    assert!(err.contains("recorded: true cost"), "{err}");
    assert!(dir.join("batches/it1.summary.json").is_file());
    assert!(out.contains("region_row"), "tessera schema regions printed the table:\n{out}");
    std::fs::remove_dir_all(&dir).unwrap();
}
