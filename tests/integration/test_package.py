"""fkfd installable: the man pages (fkfd.conf(5) generated from the key
tables), the template configuration fkfd refuses, make install / make
uninstall, and the Debian package (make deb: debhelper, lintian).

The man pages and the template are built by `make all` (build/man/,
build/fkfd.conf.template); make deb builds in its own folder under
tmp_path, with its own copy of the tree."""

import os
import re
import shutil
import subprocess

import pytest

import plantrun as pr

ROOT = pr.ROOT
MAN = os.path.join(pr.BUILD, "man")
TEMPLATE = os.path.join(pr.BUILD, "fkfd.conf.template")
REASON = ("this is fkfd's template configuration: describe your plant "
          "(README, \"Running in production\") and delete this line")


def run(args, **kw):
    kw.setdefault("capture_output", True)
    kw.setdefault("text", True)
    kw.setdefault("timeout", 300)
    return subprocess.run(args, **kw)


def built(path):
    if not os.path.exists(path):
        pytest.fail("%s is missing: run `make all` first" % path)
    return path


def version():
    r = run([pr.need(pr.FKFD), "--version"])
    assert r.returncode == 0, r.stderr
    return r.stdout.split()[1]


# ---- man pages ---------------------------------------------------------------

@pytest.mark.parametrize("page", ["fkfd.8", "fkfd.conf.5", "fkfd-spy.1"])
def test_man_page_renders_without_warnings(page):
    path = built(os.path.join(MAN, page))
    r = run(["groff", "-man", "-Tutf8", "-ww", "-z", path])
    assert r.returncode == 0 and r.stderr == "", r.stderr
    # as a user reads it: man -l, with groff's warnings on
    r = run(["man", "--warnings=w", "-l", path], env=dict(os.environ, MANPAGER="cat",
                                                          MANWIDTH="80", LANG="C.UTF-8"))
    assert r.returncode == 0 and r.stderr == "", r.stderr
    assert len(r.stdout.splitlines()) > 40
    # the version from main.c, in the header of every page
    assert re.search(r'^\.TH .*"fkfd %s"' % re.escape(version()),
                     open(path).read(), re.M), page


def conf_keys():
    """Every key `fkfd --keys` prints (its first column)."""
    r = run([pr.need(pr.FKFD), "--keys"])
    assert r.returncode == 0, r.stderr
    keys = [ln.split()[0] for ln in r.stdout.splitlines() if ln and not ln.startswith("#")]
    assert len(keys) > 50
    return keys


def test_conf_man_page_is_the_key_table():
    path = built(os.path.join(MAN, "fkfd.conf.5"))
    text = open(path).read()
    # build/man/fkfd.conf.5 is what this fkfd prints, not a stale copy
    r = run([pr.need(pr.FKFD), "--keys=man"])
    assert r.returncode == 0 and r.stdout == text
    keys_section = text.split("\n.SH KEYS\n", 1)[1].split("\n.SH ", 1)[0]
    entries = re.findall(r"^\.TP\n\.B (\S+)$", keys_section, re.M)
    names = [e.replace("\\-", "-") for e in entries]
    keys = conf_keys()
    assert sorted(names) == sorted(keys), set(names) ^ set(keys)
    assert len(names) == len(set(names))
    # type, default, range and description, as --keys gives them
    i = text.index(".B calibration.window\n")
    assert text[i:].split("\n")[1] == "int, default \\fB600\\fR, range [0, 10000000]."
    assert run([pr.need(pr.FKFD), "--keys=roff"]).returncode == 2


def test_fkfd_man_page_documents_every_option():
    page = open(built(os.path.join(MAN, "fkfd.8"))).read()
    r = run([pr.need(pr.FKFD), "--help"])
    assert r.returncode == 0
    opts = set(re.findall(r"--([a-z][a-z-]*)", r.stdout))
    assert {"config", "check", "keys", "replay", "version"} <= opts
    missing = [o for o in sorted(opts) if "\\-\\-" + o.replace("-", "\\-") not in page]
    assert not missing, "fkfd.8 does not describe --%s" % ", --".join(missing)
    for section in ("OPTIONS", "SIGNALS", "EXIT STATUS", "ENVIRONMENT", "FILES", "SEE ALSO"):
        assert "\n.SH %s\n" % section in page, section
    for word in ("STATE_DIRECTORY", "LCM_DEFAULT_URL", "SIGHUP", "SIGTERM"):
        assert word in page, word


# ---- the template ------------------------------------------------------------

def template_line(path):
    lines = open(path).read().splitlines()
    assert lines.count("template = true;") == 1
    return lines.index("template = true;") + 1


def test_template_is_refused_with_one_line():
    path = built(TEMPLATE)
    line = template_line(path)
    assert line < 40  # near the top, where the header says what to do
    r = run([pr.need(pr.FKFD), "-c", path])
    assert r.returncode == 1  # the configuration error status
    assert r.stderr == "%s:%d: template: %s\n" % (path, line, REASON)
    # --check, --register-map: the same refusal
    for mode in ("--check", "--register-map"):
        r = run([pr.need(pr.FKFD), "-c", path, mode])
        assert r.returncode == 1 and r.stderr.endswith(": template: %s\n" % REASON), mode


def test_readme_quotes_the_refusal():
    line = template_line(built(TEMPLATE))
    readme = open(os.path.join(ROOT, "README.md")).read()
    assert "\n    /etc/fkfd/fkfd.conf:%d: template: %s\n" % (line, REASON) in readme


def test_template_is_the_reference_without_its_line(tmp_path):
    """Delete the line, and the template is conf/fkfd.conf's plant:
    every key, loading as conf/fkfd.conf does (which keeps template =
    false and loads as it is)."""
    lines = open(built(TEMPLATE)).read().splitlines(True)
    edited = tmp_path / "fkfd.conf"
    edited.write_text("".join(ln for ln in lines if ln != "template = true;\n"))
    shutil.copy(os.path.join(ROOT, "conf", "demo.dbc"), str(tmp_path))  # its CAN example
    r = run([pr.need(pr.FKFD), "-c", str(edited), "--check"])
    assert r.returncode == 0, r.stderr
    ref = open(os.path.join(ROOT, "conf", "fkfd.conf")).read()
    assert "\ntemplate = false;\n" in ref
    body = ref.split("\ntemplate = false;\n", 1)[1]
    assert edited.read_text().endswith(body)
    r = run([pr.need(pr.FKFD), "-c", os.path.join(ROOT, "conf", "fkfd.conf"), "--check"])
    assert r.returncode == 0, r.stderr


# ---- make install / make uninstall ---------------------------------------------

def test_install_uninstall_leaves_nothing(tmp_path):
    dest = tmp_path / "root"
    dest.mkdir()
    args = ["make", "-s", "DESTDIR=%s" % dest, "PREFIX=/usr"]
    r = run(args + ["install"], cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    files = [f for f in pr.tree(str(dest)) if os.path.isfile(os.path.join(str(dest), f))]
    units = ["etc/systemd/system/" + u for u in ("fkfd.service", "fkfd.socket")
             if os.path.exists(os.path.join(ROOT, "systemd", u))]
    want = ["etc/fkfd/fkfd.conf", "usr/bin/fkfd-spy", "usr/sbin/fkfd",
            "usr/share/doc/fkfd/README.md", "usr/share/doc/fkfd/demo.conf",
            "usr/share/doc/fkfd/demo.dbc", "usr/share/doc/fkfd/fkfd.conf",
            "usr/share/fkfd/fkf.lcm", "usr/share/fkfd/fkf_types.jar",
            "usr/share/man/man1/fkfd-spy.1", "usr/share/man/man5/fkfd.conf.5",
            "usr/share/man/man8/fkfd.8"] + units
    assert files == sorted(want)
    # the units' paths follow PREFIX
    for u in units:
        text = (dest / u).read_text()
        assert "/usr/local" not in text, u
    service = (dest / "etc/systemd/system/fkfd.service").read_text()
    assert "\nExecStart=/usr/sbin/fkfd -c /etc/fkfd/fkfd.conf" in service
    # the installed fkfd refuses the installed template, with the one line
    conf = str(dest / "etc/fkfd/fkfd.conf")
    r = run([str(dest / "usr/sbin/fkfd"), "-c", conf])
    assert r.returncode == 1
    assert r.stderr == "%s:%d: template: %s\n" % (conf, template_line(conf), REASON)
    # the installed launcher uses the installed types jar
    spy = (dest / "usr/bin/fkfd-spy").read_text()
    assert "\nINSTALLED_JAR=/usr/share/fkfd/fkf_types.jar\n" in spy

    r = run(args + ["uninstall"], cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    assert pr.tree(str(dest)) == []

    # an edited configuration survives uninstall, and a reinstall
    run(args + ["install"], cwd=ROOT, check=True)
    (dest / "etc/fkfd/fkfd.conf").write_text("# my plant\n")
    run(args + ["install"], cwd=ROOT, check=True)
    r = run(args + ["uninstall"], cwd=ROOT)
    assert r.returncode == 0 and "keeping" in r.stdout, r.stdout + r.stderr
    assert pr.tree(str(dest)) == ["etc", "etc/fkfd", "etc/fkfd/fkfd.conf"]
    assert (dest / "etc/fkfd/fkfd.conf").read_text() == "# my plant\n"


# ---- make deb ------------------------------------------------------------------

def test_make_deb(tmp_path, made_deb):
    """debhelper builds the package in a copy of the tree; lintian passes
    (make deb fails on any lintian error); the files are where Debian
    wants them; the debug symbols are in fkfd-dbgsym.  (The build is
    conftest's made_deb, which test_systemd installs too.)"""
    build = made_deb.build
    r = made_deb.check()
    assert "\nE: " not in "\n" + r.stdout + r.stderr
    ver = version()
    arch = run(["dpkg", "--print-architecture"]).stdout.strip()
    deb = build / "deb" / ("fkfd_%s_%s.deb" % (ver, arch))
    dbg = build / "deb" / ("fkfd-dbgsym_%s_%s.deb" % (ver, arch))
    assert deb.exists() and dbg.exists(), os.listdir(str(build / "deb"))
    # the tree stays clean: debhelper wrote into the copy, not into debian/
    assert pr.tree(os.path.join(ROOT, "debian")) == made_deb.debian_before

    listing = run(["dpkg-deb", "-c", str(deb)]).stdout
    files = {ln.split()[-1].lstrip(".") for ln in listing.splitlines()
             if not ln.startswith("d")}
    # where debian/rules puts the units: systemd's own unit folder
    unit_dir = run(["pkg-config", "--variable=systemdsystemunitdir", "systemd"]).stdout.strip()
    unit_dir = unit_dir or "/lib/systemd/system"
    want = {"/usr/sbin/fkfd", "/usr/bin/fkfd-spy", "/etc/fkfd/fkfd.conf",
            unit_dir + "/fkfd.service", "/usr/share/fkfd/fkf.lcm",
            "/usr/share/fkfd/fkf_types.jar", "/usr/share/man/man8/fkfd.8.gz",
            "/usr/share/man/man5/fkfd.conf.5.gz", "/usr/share/man/man1/fkfd-spy.1.gz",
            "/usr/share/doc/fkfd/README.md", "/usr/share/doc/fkfd/copyright"}
    if os.path.exists(os.path.join(ROOT, "systemd", "fkfd.socket")):
        want.add(unit_dir + "/fkfd.socket")
    assert want <= files, want - files

    info = tmp_path / "x"
    run(["dpkg-deb", "-x", str(deb), str(info)], check=True)
    run(["dpkg-deb", "-e", str(deb), str(info / "DEBIAN")], check=True)
    # the template, as a conffile
    assert (info / "DEBIAN/conffiles").read_text().split() == ["/etc/fkfd/fkfd.conf"]
    assert (info / "etc/fkfd/fkfd.conf").read_bytes() == open(built(TEMPLATE), "rb").read()
    unit = (info / unit_dir.lstrip("/") / "fkfd.service").read_text()
    assert "\nExecStart=/usr/sbin/fkfd -c /etc/fkfd/fkfd.conf" in unit
    assert "/usr/local" not in unit
    # the binary stripped, its debug information in the dbgsym package
    sections = run(["readelf", "-S", str(info / "usr/sbin/fkfd")]).stdout
    assert ".symtab" not in sections and ".debug_info" not in sections
    build_id = re.search(r"Build ID: ([0-9a-f]+)",
                         run(["readelf", "-n", str(info / "usr/sbin/fkfd")]).stdout).group(1)
    dbg_files = run(["dpkg-deb", "-c", str(dbg)]).stdout
    assert "/usr/lib/debug/.build-id/%s/%s.debug" % (build_id[:2], build_id[2:]) in dbg_files
    # the package's version is main.c's
    control = (info / "DEBIAN/control").read_text()
    assert "\nVersion: %s\n" % ver in control
    # the packaged fkfd runs, and refuses the packaged template
    r = run([str(info / "usr/sbin/fkfd"), "-c", str(info / "etc/fkfd/fkfd.conf")])
    assert r.returncode == 1 and r.stderr.endswith(": template: %s\n" % REASON)
