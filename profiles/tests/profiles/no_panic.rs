//! No input makes the parser panic.

use super::*;

fn sample_bytes() -> Vec<Vec<u8>> {
    SAMPLE_FILES
        .iter()
        .map(|f| std::fs::read(helloworld().join(f)).expect("sample"))
        .collect()
}

#[derive(Debug, Clone)]
enum Mutation {
    Flip(usize, u8),
    Insert(usize, u8),
    InsertText(usize, &'static str),
    Delete(usize, usize),
    Truncate(usize),
}

fn apply(mut bytes: Vec<u8>, muts: &[Mutation]) -> Vec<u8> {
    for m in muts {
        let n = bytes.len().max(1);
        match m {
            Mutation::Flip(i, b) => {
                if !bytes.is_empty() {
                    let i = i % n;
                    bytes[i] ^= b;
                }
            }
            Mutation::Insert(i, b) => bytes.insert(i % (bytes.len() + 1), *b),
            Mutation::InsertText(i, t) => {
                let at = i % (bytes.len() + 1);
                bytes.splice(at..at, t.bytes());
            }
            Mutation::Delete(i, len) => {
                if !bytes.is_empty() {
                    let start = i % n;
                    let end = (start + len).min(bytes.len());
                    bytes.drain(start..end);
                }
            }
            Mutation::Truncate(i) => bytes.truncate(i % n),
        }
    }
    bytes
}

const SNIPPETS: &[&str] = &[
    "<",
    ">",
    "</",
    "/>",
    "<!--",
    "-->",
    "&",
    "&amp;",
    "&#0;",
    "&#xFFFFFF;",
    "\"",
    "'",
    "<![CDATA[",
    "]]>",
    "<?xml version=\"1.0\"?>",
    "<period>",
    "</period>",
    "-1",
    "0",
    "1e99",
    "99999999999999999999",
    "0.0000001",
    "<priority>",
    "</priority>",
    "<core>",
    "auto",
    "<data_port>",
    "</data_port>",
    "<subcomponent>",
    "<reference>",
    "../",
    "/etc/passwd",
    "hello.xml",
    "HelloMaker.xml",
    "std::vector<std::vector<int>>",
    "\u{feff}",
    "\u{0}",
    "é",
    "\r\n",
];

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (any::<usize>(), 1u8..=255).prop_map(|(i, b)| Mutation::Flip(i, b)),
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Mutation::Insert(i, b)),
        (any::<usize>(), prop::sample::select(SNIPPETS))
            .prop_map(|(i, t)| Mutation::InsertText(i, t)),
        (any::<usize>(), 1usize..64).prop_map(|(i, n)| Mutation::Delete(i, n)),
        any::<usize>().prop_map(Mutation::Truncate),
    ]
}

/// Every diagnostic points into the file (or at the whole file).
fn assert_sane(bytes: &[u8], diags: &[Diagnostic]) {
    let lines = bytes.iter().filter(|&&b| b == b'\n').count() as u32 + 1;
    for d in diags {
        assert!(d.location.line <= lines, "line beyond the file: {d}");
        assert!(d.location.line == 0 || d.location.column >= 1, "{d}");
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..2048)) {
        let out = parse_bytes("random.xml", &bytes);
        assert_sane(&bytes, &out.diagnostics);
    }

    #[test]
    fn mutated_samples_never_panic(which in 0usize..SAMPLE_FILES.len(), muts in prop::collection::vec(mutation(), 1..8)) {
        let bytes = apply(sample_bytes()[which].clone(), &muts);
        let out = parse_bytes(helloworld().join(SAMPLE_FILES[which]), &bytes);
        assert_sane(&bytes, &out.diagnostics);
    }

    #[test]
    fn token_soup_never_panics(tokens in prop::collection::vec(prop::sample::select(SNIPPETS), 0..64)) {
        let text: String = tokens.concat();
        let out = parse_bytes("soup.xml", text.as_bytes());
        assert_sane(text.as_bytes(), &out.diagnostics);
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// The whole check (references followed) on a mutated application or component file.
    #[test]
    fn mutated_applications_never_panic_the_check(which in prop::sample::select(vec![1usize, 2, 5]), muts in prop::collection::vec(mutation(), 1..6)) {
        let d = Dir::new();
        let originals = sample_bytes();
        for (f, b) in SAMPLE_FILES.iter().zip(&originals) {
            std::fs::write(d.path(f), b).expect("write");
        }
        let target = match which { 1 => "HelloMaker.xml", 2 => "MessagePrinter.xml", _ => "hello.xml" };
        let idx = SAMPLE_FILES.iter().position(|f| *f == target).expect("sample");
        let mutated = apply(originals[idx].clone(), &muts);
        std::fs::write(d.path(target), &mutated).expect("write");
        match check_file(d.path("hello.xml")) {
            Ok(o) => check_outcome_is_consistent(&o),
            Err(e) => prop_assert!(e.errors().count() >= 1),
        }
    }
}

fn check_outcome_is_consistent(o: &CheckOutcome) {
    assert!(o.diagnostics.iter().all(|d| !d.is_error()));
    if let Some(plan) = &o.plan {
        let _ = plan.to_string();
        for c in &plan.connections {
            assert!(plan.component(&c.source.component).is_some());
            assert!(plan.component(&c.target.component).is_some());
        }
    }
}
