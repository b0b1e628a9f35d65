"""The one place that depends on MuJoCo's layout fails with a message naming platform and version."""

from pathlib import Path

import mujoco
import pytest

from pamarm.robot import mujoco_c


def test_the_library_of_the_installed_mujoco_is_found() -> None:
    path = mujoco_c.library_path()
    assert path.parent == Path(mujoco.__file__).parent and "mujoco" in path.name


def test_a_missing_library_names_the_platform_the_patterns_and_the_version(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(mujoco_c.mujoco, "__file__", str(tmp_path / "__init__.py"))
    with pytest.raises(
        RuntimeError, match=rf"cannot find MuJoCo's C library .* in {tmp_path} \(platform \w+, mujoco "
    ):
        mujoco_c.library_path()


@pytest.mark.parametrize(("platform", "pattern"), [("darwin", ".dylib"), ("win32", ".dll"), ("linux", ".so")])
def test_each_platform_has_its_library_name(platform: str, pattern: str) -> None:
    assert any(pattern in p for p in mujoco_c.LIBRARY_NAMES[platform])


def test_bindings_without_pointers_are_refused_clearly() -> None:
    with pytest.raises(RuntimeError, match=r"does not expose the MjModel/MjData pointers"):
        mujoco_c.pointers(object(), object())  # type: ignore[arg-type]
