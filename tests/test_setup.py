"""libLLVM discovery and `hazestudy doctor`: clear messages instead of an LLVM abort."""

import pytest

from hazestudy.infra import llvm
from hazestudy.cli import main


def test_finds_a_suitable_libllvm(monkeypatch):
    monkeypatch.delenv(llvm.ENV_VAR, raising=False)
    choice = llvm.find_libllvm()
    assert choice.major is not None and choice.major >= llvm.MIN_LLVM_MAJOR
    assert choice.source == "search"


def test_user_setting_that_does_not_exist_is_refused(monkeypatch, tmp_path):
    monkeypatch.setenv(llvm.ENV_VAR, str(tmp_path / "libLLVM.so.19"))
    with pytest.raises(llvm.LLVMNotFoundError, match="does not exist"):
        llvm.find_libllvm()


def fake_libllvm(path, version: str):
    """A file that looks like a libLLVM of ``version`` to the version reader (ELF magic, version string)."""
    path.write_bytes(b"\x7fELF" + b"\0" * 64 + f"LLVM version {version}".encode() + b"\0" * 16)
    return path


def test_user_setting_of_too_old_a_version_is_refused(monkeypatch, tmp_path):
    old = fake_libllvm(tmp_path / "libLLVM-15.so.1", "15.0.6")
    monkeypatch.setenv(llvm.ENV_VAR, str(old))
    with pytest.raises(llvm.LLVMNotFoundError, match="libLLVM 15") as info:
        llvm.find_libllvm()
    assert "apt-get install" in str(info.value)


def test_none_found_says_what_to_install(monkeypatch):
    monkeypatch.delenv(llvm.ENV_VAR, raising=False)
    monkeypatch.setattr(llvm, "SEARCH_GLOBS", ())
    with pytest.raises(llvm.LLVMNotFoundError, match="libllvm19"):
        llvm.find_libllvm()


@pytest.mark.parametrize("name, version, major", [("libLLVM.so", "15.0.6", 15), ("libLLVM-19.so.1", "15.0.7", 15),
                                                  ("libfoo.so", "17.0.1", 17)])
def test_version_is_read_from_the_library_not_its_name(tmp_path, name, version, major):
    assert llvm.library_major(str(fake_libllvm(tmp_path / name, version))) == major


@pytest.mark.parametrize("content, reason", [(b"", "not a shared library"),
                                             (b"\x7fELF" + b"\0" * 99, "without an LLVM")])
def test_a_file_that_is_no_libllvm_is_refused(monkeypatch, tmp_path, content, reason):
    (tmp_path / "libLLVM-19.so").write_bytes(content)
    monkeypatch.setenv(llvm.ENV_VAR, str(tmp_path / "libLLVM-19.so"))
    with pytest.raises(llvm.LLVMNotFoundError, match=reason):
        llvm.find_libllvm()


def test_doctor_reports_and_succeeds(capsys):
    assert main(["doctor"]) == 0
    out = capsys.readouterr().out
    for key in ("libLLVM", "mitsuba", "drjit", "variant", "cores", "rendering: OK"):
        assert key in out
