"""libLLVM discovery and `hazestudy doctor`: clear messages instead of an LLVM abort."""

import pytest

from hazestudy import llvm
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


def test_user_setting_of_too_old_a_version_is_refused(monkeypatch, tmp_path):
    old = tmp_path / "libLLVM-15.so.1"
    old.write_bytes(b"")
    monkeypatch.setenv(llvm.ENV_VAR, str(old))
    with pytest.raises(llvm.LLVMNotFoundError, match="libLLVM 15") as info:
        llvm.find_libllvm()
    assert "apt-get install" in str(info.value)


def test_none_found_says_what_to_install(monkeypatch):
    monkeypatch.delenv(llvm.ENV_VAR, raising=False)
    monkeypatch.setattr(llvm, "SEARCH_GLOBS", ())
    with pytest.raises(llvm.LLVMNotFoundError, match="libllvm19"):
        llvm.find_libllvm()


@pytest.mark.parametrize("name, major", [("/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1", 19),
                                         ("/usr/lib/x86_64-linux-gnu/libLLVM-15.so.1", 15),
                                         ("/usr/lib/llvm-17/lib/libLLVM.so", 17)])
def test_version_from_file_name(name, major):
    assert llvm._major_from_name(name) == major


def test_doctor_reports_and_succeeds(capsys):
    assert main(["doctor"]) == 0
    out = capsys.readouterr().out
    for key in ("libLLVM", "mitsuba", "drjit", "variant", "cores", "rendering: OK"):
        assert key in out
