def test_target_fixture(target):
    assert target.name in ("sitl", "qemu")
    print(target, target.run_kwargs())
