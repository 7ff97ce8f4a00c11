//! How a lab installs hssv (docs/deploy/README.md), built from what the suite already
//! compiled: the systemd units pass `systemd-analyze verify` (with the man pages they cite),
//! the Debian package `cargo deb` packs holds the binary, the units, the configuration, the
//! completions and the man pages, and the Containerfile builds with buildah on a Debian base
//! made from this host's own files (no registry is reachable) and runs as user hssv.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn hssv_bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_hssv"))
}

fn fresh(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("deploy").join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn ok(what: &str, out: std::io::Result<Output>) -> String {
    let out = out.unwrap_or_else(|e| panic!("{what}: {e}"));
    let said = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{what}: {}\n{said}", out.status);
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn have(tool: &str) -> bool {
    Command::new(tool).arg("--version").output().is_ok_and(|o| o.status.success())
}

/// The units as installed, pointing at the suite's binary, with the pages they cite on MANPATH.
fn units_in(dir: &Path) -> Vec<PathBuf> {
    let man = dir.join("man");
    ok("hssv man", Command::new(hssv_bin()).arg("man").arg(man.join("man1")).output());
    ["hssv.service", "hssv-agent.service"]
        .iter()
        .map(|u| {
            let text = std::fs::read_to_string(root().join("docs/deploy/systemd").join(u)).unwrap();
            assert!(text.contains("ExecStart=/usr/bin/hssv "), "{u}");
            let path = dir.join(u);
            std::fs::write(&path, text.replace("/usr/bin/hssv", hssv_bin().to_str().unwrap())).unwrap();
            path
        })
        .collect()
}

fn verify(units: &[PathBuf], man: &Path) -> Output {
    Command::new("systemd-analyze").arg("verify").args(units).env("MANPATH", man).output().unwrap()
}

#[test]
fn the_systemd_units_pass_systemd_analyze_verify() {
    if !have("systemd-analyze") {
        crate::support::tool_missing("deploy systemd units", "systemd-analyze is missing (Debian's systemd)");
        return;
    }
    let dir = fresh("units");
    let units = units_in(&dir);
    let out = verify(&units, &dir.join("man"));
    let said = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success() && said.trim().is_empty(), "systemd-analyze verify: {said}");
    let serve = std::fs::read_to_string(&units[0]).unwrap();
    let agent = std::fs::read_to_string(&units[1]).unwrap();
    for unit in [&serve, &agent] {
        for key in ["Restart=", "LimitRTPRIO=90", "LimitMEMLOCK=infinity", "StateDirectory=hssv", "User=hssv"]
        {
            assert!(unit.contains(key), "{key} in\n{unit}");
        }
    }
    assert!(agent.contains("LoadCredential=token:") && agent.contains("--token-file %d/token"), "{agent}");
    assert!(agent.contains(" agent ") && agent.contains("--rig "), "{agent}");
    // The verifier catches what a typo would break (it is not a check that always passes).
    let bad = dir.join("hssv.service");
    std::fs::write(&bad, serve.replace("Restart=on-failure", "Restart=sometimes")).unwrap();
    let out = verify(&[bad], &dir.join("man"));
    assert!(String::from_utf8_lossy(&out.stderr).contains("sometimes"), "{out:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_agent_reads_its_token_from_a_credential_file() {
    let dir = fresh("token-file");
    let run = |file: &Path| {
        Command::new(hssv_bin())
            .args(["agent", "--server", "http://127.0.0.1:9", "--slots", "1", "--exit-when-idle", "0"])
            .arg("--token-file")
            .arg(file)
            .env_remove("HSSV_TOKEN")
            .output()
            .unwrap()
    };
    let missing = run(&dir.join("none"));
    assert_eq!(missing.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&missing.stderr).contains("--token-file"), "{missing:?}");
    let two = dir.join("two");
    std::fs::write(&two, "one two\n").unwrap();
    let out = run(&two);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("alone on one line"), "{out:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn cargo_deb_packs_the_binary_units_configuration_completions_and_man_pages() {
    let has_deb = Command::new("cargo").args(["deb", "--version"]).output().is_ok_and(|o| o.status.success());
    if !has_deb || !have("dpkg-deb") {
        crate::support::tool_missing(
            "deploy cargo deb",
            "cargo-deb or dpkg-deb is missing (scripts/test-all installs them)",
        );
        return;
    }
    // The package's assets beside the binary the suite built (scripts/package-deb does the
    // same after a release build); `--no-build` packs them without compiling. They sit in a
    // target folder of their own: `cargo test` holds the suite's while it runs.
    let target = fresh("deb-target");
    let bin_dir = target.join("debug");
    std::fs::create_dir_all(&bin_dir).unwrap();
    std::fs::hard_link(hssv_bin(), bin_dir.join("hssv"))
        .or_else(|_| std::fs::copy(hssv_bin(), bin_dir.join("hssv")).map(|_| ()))
        .unwrap();
    let assets = bin_dir.join("assets");
    ok("hssv man", Command::new(hssv_bin()).arg("man").arg(assets.join("man")).output());
    std::fs::create_dir_all(assets.join("completions")).unwrap();
    for (shell, file) in [("bash", "hssv.bash"), ("zsh", "_hssv"), ("fish", "hssv.fish")] {
        let script = ok("hssv completions", Command::new(hssv_bin()).args(["completions", shell]).output());
        std::fs::write(assets.join("completions").join(file), script).unwrap();
    }
    let out = fresh("deb");
    ok(
        "cargo deb",
        Command::new("cargo")
            .args(["deb", "--no-build", "--profile", "dev", "--fast", "-o"])
            .arg(&out)
            .env("CARGO_TARGET_DIR", &target)
            .current_dir(root())
            .output(),
    );
    let deb = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|e| e == "deb"));
    let deb = deb.expect("a .deb");
    let listing = ok("dpkg-deb -c", Command::new("dpkg-deb").arg("-c").arg(&deb).output());
    let files: Vec<(&str, &str)> = listing
        .lines()
        .filter_map(|l| {
            let mut w = l.split_whitespace();
            let mode = w.next()?;
            Some((mode, w.last()?))
        })
        .collect();
    let has = |path: &str| files.iter().find(|(_, p)| *p == path).map(|(m, _)| *m);
    assert_eq!(has("./usr/bin/hssv"), Some("-rwxr-xr-x"), "{listing}");
    for path in [
        "./usr/lib/systemd/system/hssv.service",
        "./usr/lib/systemd/system/hssv-agent.service",
        "./etc/hssv/hssv.toml",
        "./usr/share/bash-completion/completions/hssv",
        "./usr/share/zsh/vendor-completions/_hssv",
        "./usr/share/fish/vendor_completions.d/hssv.fish",
        "./usr/share/man/man1/hssv.1",
        "./usr/share/man/man1/hssv-serve.1",
        "./usr/share/man/man1/hssv-agent.1",
        "./usr/share/man/man1/hssv-token-create.1",
    ] {
        assert_eq!(has(path), Some("-rw-r--r--"), "{path} in\n{listing}");
    }
    let pages = files.iter().filter(|(_, p)| p.starts_with("./usr/share/man/man1/hssv")).count();
    let written = std::fs::read_dir(assets.join("man")).unwrap().count();
    assert_eq!(pages, written, "every page hssv man writes");
    let info = ok("dpkg-deb -I", Command::new("dpkg-deb").arg("-I").arg(&deb).output());
    assert!(info.contains("Package: hssv") && info.contains("adduser"), "{info}");
    assert!(info.contains("conffiles"), "the configuration is a conffile: {info}");
    let postinst =
        ok("dpkg-deb -I postinst", Command::new("dpkg-deb").arg("-I").arg(&deb).arg("postinst").output());
    assert!(postinst.contains("adduser --system") && postinst.contains("systemctl"), "{postinst}");
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_dir_all(&target);
}

/// buildah on private storage under `dir`, chroot isolation (no namespaces needed).
fn buildah(dir: &Path) -> Command {
    let mut c = Command::new("buildah");
    c.arg("--root")
        .arg(dir.join("storage"))
        .arg("--runroot")
        .arg(dir.join("run"))
        .args(["--storage-driver", "vfs"]);
    c
}

/// A Debian base image from this host's own files: a shell, `groupadd`, `useradd` and the libraries they
/// and the hssv binary load (the host is Debian 12, the release the Containerfile names).
fn host_base(dir: &Path) {
    let rootfs = dir.join("base/rootfs");
    let tools = ["/bin/sh", "/usr/sbin/groupadd", "/usr/sbin/useradd"];
    let mut files: Vec<PathBuf> = tools.iter().map(PathBuf::from).collect();
    for exe in tools.iter().map(PathBuf::from).chain([hssv_bin()]) {
        let ldd = ok("ldd", Command::new("ldd").arg(&exe).output());
        files.extend(ldd.split_whitespace().filter(|w| w.starts_with('/')).map(PathBuf::from));
    }
    for f in files {
        let to = rootfs.join(f.strip_prefix("/").unwrap());
        std::fs::create_dir_all(to.parent().unwrap()).unwrap();
        std::fs::copy(&f, &to).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
    }
    for (file, text) in [
        ("etc/passwd", "root:x:0:0:root:/root:/bin/sh\n"),
        ("etc/group", "root:x:0:\n"),
        ("etc/shadow", "root:*:19000:0:99999:7:::\n"),
        ("etc/gshadow", "root:*::\n"),
    ] {
        std::fs::create_dir_all(rootfs.join(file).parent().unwrap()).unwrap();
        std::fs::write(rootfs.join(file), text).unwrap();
    }
    std::fs::create_dir_all(rootfs.join("tmp")).unwrap();
    std::fs::write(dir.join("base/Containerfile"), "FROM scratch\nCOPY rootfs/ /\n").unwrap();
    ok(
        "buildah bud (base)",
        buildah(dir)
            .args(["bud", "--isolation", "chroot", "-q", "-t", "localhost/hssv-test-debian"])
            .arg(dir.join("base"))
            .output(),
    );
}

#[test]
fn the_containerfile_builds_with_buildah_and_runs_hssv_as_a_non_root_user() {
    if !have("buildah") {
        crate::support::tool_missing("deploy container", "buildah is missing (Debian's buildah)");
        return;
    }
    let started = std::time::Instant::now();
    let dir = fresh("image");
    host_base(&dir);
    // The build context: the Containerfile and its configuration, and the suite's binary
    // where the prebuilt stage takes it (a hard link: nothing is compiled or copied twice).
    let ctx = dir.join("ctx");
    std::fs::create_dir_all(ctx.join("target/release")).unwrap();
    std::fs::create_dir_all(ctx.join("docs/deploy")).unwrap();
    std::fs::hard_link(hssv_bin(), ctx.join("target/release/hssv"))
        .or_else(|_| std::fs::copy(hssv_bin(), ctx.join("target/release/hssv")).map(|_| ()))
        .unwrap();
    for f in ["Containerfile", "hssv.toml"] {
        std::fs::copy(root().join("docs/deploy").join(f), ctx.join("docs/deploy").join(f)).unwrap();
    }
    ok(
        "buildah bud",
        buildah(&dir)
            .args(["bud", "--isolation", "chroot", "-q"])
            .args(["--build-arg", "DEBIAN=localhost/hssv-test-debian", "--build-arg", "BINARY=prebuilt"])
            .args(["-f", "docs/deploy/Containerfile", "-t", "localhost/hssv-test"])
            .arg(&ctx)
            .current_dir(&ctx)
            .output(),
    );
    let config = ok(
        "buildah inspect",
        buildah(&dir)
            .args(["inspect", "--format", "{{.OCIv1.Config.User}}|{{.OCIv1.Config.Entrypoint}}|{{.OCIv1.Config.Cmd}}|{{.OCIv1.Config.WorkingDir}}"])
            .arg("localhost/hssv-test")
            .output(),
    );
    assert_eq!(
        config.trim(),
        "hssv|[/usr/bin/hssv]|[serve --config /etc/hssv/hssv.toml]|/var/lib/hssv",
        "the image's user and entry points"
    );
    let ctr = ok("buildah from", buildah(&dir).args(["from", "-q", "localhost/hssv-test"]).output());
    let ctr = ctr.trim();
    let run = |args: &[&str]| {
        ok(
            &format!("buildah run {args:?}"),
            buildah(&dir).args(["run", "--isolation", "chroot", ctr, "--"]).args(args).output(),
        )
    };
    assert!(run(&["/usr/bin/hssv", "--version"]).starts_with("hssv "));
    assert!(run(&["/usr/bin/hssv", "agent", "--help"]).contains("--server"));
    // The user may write its data folder and nothing of the system's.
    let owner = run(&[
        "/bin/sh",
        "-c",
        "test -w /var/lib/hssv && test ! -w /usr/bin && test ! -w /etc/hssv && echo ok",
    ]);
    assert_eq!(owner.trim(), "ok");
    let users =
        run(&["/bin/sh", "-c", "while read l; do case $l in hssv:*) echo $l;; esac; done < /etc/passwd"]);
    assert!(users.starts_with("hssv:x:10001:10001:"), "{users}");
    let _ = buildah(&dir).args(["rm", ctr]).output();
    let _ = buildah(&dir).args(["rmi", "--all", "--force"]).output();
    let _ = std::fs::remove_dir_all(&dir);
    eprintln!("the image built and ran in {:.1} s", started.elapsed().as_secs_f64());
}
