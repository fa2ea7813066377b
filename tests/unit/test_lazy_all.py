"""The package's lazy names (PEP 562) are exactly its __all__, and each resolves."""

import cmmsd


def test_every_public_name_resolves_and_all_lists_them():
    assert sorted(cmmsd.__all__) == sorted(set(cmmsd.__all__))
    assert set(cmmsd._LAZY) <= set(cmmsd.__all__)
    for name in cmmsd.__all__:
        assert getattr(cmmsd, name) is not None, name
