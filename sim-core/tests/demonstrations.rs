use kinevo_sim::Experiment;
use kinevo_sim::demonstration::demonstrate;

#[test]
#[ignore]
fn explore_demonstrations() {
    for kind in ["reach", "grasp"] {
        let e = Experiment::from_toml_str(&format!("name = \"d\"\n[task]\nkind = \"{kind}\"\n[fitness]\nformula = \"dist\"\n")).unwrap();
        for i in 0..4 {
            let d = demonstrate(&e, i);
            let last = d.postures.last().unwrap();
            println!("{kind} {i}: first palm {:.3?} succeeded {} steps {} last posture {:.2?}", &d.inputs[0][..2], d.succeeded, d.inputs.len(), last);
        }
    }
}
