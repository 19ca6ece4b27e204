//! Isosurfaces through the wire: an Image with `"mode": "iso"` is drawn (by the CPU ray caster
//! on any server) and repeatable; a level outside the cube's values, a missing or malformed
//! `iso`, are refused naming the field, and the session goes on.

use crate::common;

use common::Harness;
use serde_json::{json, Value};

fn iso_image(levels: Value) -> Value {
    json!({"type": "Image", "width": 64, "height": 48, "format": "png", "binary": true, "mode": "iso",
           "iso": {"levels": levels},
           "camera": {"position": [150, 90, 100], "focal_point": [48, 35, 20], "view_up": [0, 0, 1]},
           "transfer_function": {"colors": [[0, 1, 1, 1]], "opacity": [[0, 0], [1, 1]]}})
}

#[test]
fn isosurface_stills_are_drawn_and_bad_levels_refused() {
    let mut harness = Harness::new(cube::Shape3::new(97, 70, 41));
    harness.reply(json!({"type": "FileSelect", "file": "cube.fits"}));
    let levels = json!([[4.0, 1.0, 0.5, 0.2, 0.4], [12.0, 0.3, 0.8, 1.0, 1.0]]);
    let first = harness.reply(iso_image(levels.clone()));
    assert_eq!(first[0].0["type"], "Image", "{}", first[0].0);
    let png = image::load_from_memory(&first[0].1).unwrap().to_rgb8();
    let lit = png.pixels().filter(|p| p.0 != [0, 0, 0]).count();
    assert!(lit > 100, "the surfaces show: {lit} pixels");
    assert_eq!(harness.reply(iso_image(levels))[0].1, first[0].1, "repeatable");

    for (request, words) in [
        (
            iso_image(json!([[4.0, 1, 1, 1, 1], [1e6, 1, 1, 1, 1]])),
            vec!["iso.levels[1]", "outside the data's range"],
        ),
        (iso_image(json!([])), vec!["1 to 8"]),
        (iso_image(json!([[4.0, 1, 1, 1]])), vec!["Image"]),
        (
            {
                let mut r = iso_image(json!([[4.0, 1, 1, 1, 1]]));
                r.as_object_mut().unwrap().remove("iso");
                r
            },
            vec!["needs iso.levels"],
        ),
    ] {
        let frames = harness.reply(request.clone());
        let reply = &frames[0].0;
        assert_eq!(reply["type"], "Error", "{request}: {reply}");
        assert_eq!(reply["code"], "bad_field", "{reply}");
        for word in words {
            assert!(reply["message"].as_str().unwrap().contains(word), "{reply} lacks {word}");
        }
    }
    assert_eq!(harness.reply(iso_image(json!([[4.0, 1, 1, 1, 1]])))[0].0["type"], "Image");
}
