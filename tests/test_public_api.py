import simcrowd


def test_every_public_name_resolves() -> None:
    for name in simcrowd.__all__:
        assert getattr(simcrowd, name) is not None, name
    assert len(set(simcrowd.__all__)) == len(simcrowd.__all__)
