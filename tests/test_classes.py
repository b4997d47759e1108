from curbside import classes


def test_fixed_codes_from_design():
    fixed = {1: "unclassified", 2: "ground", 4: "bush", 5: "tree", 6: "building", 7: "low_noise", 11: "road",
             18: "high_noise", 64: "sidewalk", 65: "curb", 66: "road_marking", 67: "pole", 68: "pedestrian",
             69: "vehicle", 70: "wall", 71: "cone"}
    for code, name in fixed.items():
        assert classes.name_of(code) == name and classes.code_of(name) == code


def test_colours_are_distinct_for_curbside_codes():
    colours = {classes.color_of(c) for c in classes.CURBSIDE_CODES}
    assert len(colours) == len(classes.CURBSIDE_CODES)
    assert classes.color_table([11, 64, 300]).shape == (3, 3)
