"""The dataset card states what a run made, from what, under which terms, and how to load it."""

from artiaug.card import DEMO_TERMS, PARTNET_TERMS, CardFacts, ReferenceCounts, dataset_card, loading_code


def _facts(**change) -> CardFacts:
    facts = CardFacts(category="Bucket", seed=3, per_shape=2, settings_source=None, shots=["100431", "100435"],
                      demo=False, counts=[ReferenceCounts("100431", 3, 2, 1, 1, 0, {"sweep": 1}),
                                          ReferenceCounts("100435", 2, 2, 2, 0, 0, {})],
                      example="100431-000", mjcf=False, sheets=["contact_sheets/100431.png"],
                      animations=["animations/100431.gif", "animations/100431-000.gif"])
    for key, value in change.items():
        setattr(facts, key, value)
    return facts


def test_a_card_of_partnet_shots_gives_counts_terms_pictures_and_loading_code():
    card = dataset_card(_facts())
    assert card.startswith("# Bucket: 4 generated articulated objects")
    assert "| 100431 | 3 | 2 | 1 | 1 | 0 | sweep 1 |" in card and "| 100435 | 2 | 2 | 2 | 0 | 0 | - |" in card
    assert "4 of 5 attempts accepted (80.0%)" in card and "seed 3" in card and "settings by default" in card
    assert PARTNET_TERMS in card and DEMO_TERMS not in card
    assert "![contact_sheets/100431.png](contact_sheets/100431.png)" in card
    assert "[100431-000](animations/100431-000.gif)" in card
    assert "`model.xml`" not in card.split("## Counts")[0]
    for simulator in ("MuJoCo", "PyBullet", "SAPIEN", "Genesis"):
        assert f"### {simulator}\n\n```python\n" in card


def test_loading_code_reads_the_mjcf_where_there_is_one_and_the_urdf_everywhere_else():
    with_mjcf, without = loading_code("x-000", True), loading_code("x-000", False)
    assert '"x-000/model.xml"' in with_mjcf["MuJoCo"] and '"x-000/mobility.urdf"' in without["MuJoCo"]
    for code in (with_mjcf, without):
        assert all('"x-000/mobility.urdf"' in code[s] for s in ("PyBullet", "SAPIEN", "Genesis"))
        for text in code.values():
            compile(text, "<card>", "exec")


def test_a_card_of_demo_shots_says_so_and_one_without_samples_gives_no_loading_code():
    card = dataset_card(_facts(demo=True, example=None, counts=[ReferenceCounts("s", 2, 0, 0, 0, 0, {"rest": 2})]))
    assert DEMO_TERMS in card and PARTNET_TERMS not in card and "## Loading" not in card
    assert "0 of 2 attempts accepted (0.0%)" in card
