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


def test_asprs_names_for_standard_codes():
    assert classes.class_name(4) == "medium vegetation" and classes.class_name(5) == "high vegetation"
    assert classes.class_name(14) == "wire conductor (phase)" and classes.class_name(13) == "wire guard (shield)"
    assert classes.class_name(19) == "overhead structure" and classes.class_name(22) == "temporal exclusion"
    assert classes.class_name(40) == "reserved 40"
    # the ASPRS table wins over a producer's lookup and over curbside's own short names below 64
    assert classes.class_name(4, {4: "bush"}, curbside=True) == "medium vegetation"


def test_legacy_point_formats_name_8_and_12_as_their_table():
    assert classes.class_name(8, point_format=1) == "model key-point"
    assert classes.class_name(12, point_format=3) == "overlap"
    assert classes.class_name(8, point_format=6) == "reserved 8"


def test_user_classes_named_only_by_the_file():
    assert classes.class_name(65) == "user class 65"  # anyone's 65: not curbside's curb
    assert classes.class_name(65, {65: "Bollard"}) == "Bollard"
    assert classes.class_name(65, curbside=True) == "curb" and classes.class_name(66, curbside=True) == "road marking"
    assert classes.class_name(200, curbside=True) == "user class 200"


def test_lookup_vlr_and_file_meta():
    from laspy.vlrs.known import ClassificationLookupVlr

    vlr = ClassificationLookupVlr()
    vlr[65] = "kerb"
    assert classes.class_name(65, vlr) == "kerb"
    meta = {"las_class_lookup": None, "las_point_format": 6, "curbside_provenance": {"software": "curbside", "classes_by": "curbside"}}
    assert classes.file_class_names([2, 65, 65, 14], meta) == {2: "ground", 14: "wire conductor (phase)", 65: "curb"}
    assert classes.file_class_names([65], {"las_class_lookup": None})[65] == "user class 65"
    converted = {"las_class_lookup": None, "curbside_provenance": {"software": "curbside", "classes_by": "source"}}
    assert classes.file_class_names([65], converted)[65] == "user class 65"  # curbside only converted it
