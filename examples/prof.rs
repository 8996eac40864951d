use avs::scenario::Scenario;
use avs::sim::render::raster::Scene;
fn main() {
    let scenario = Scenario::load("default").unwrap();
    let world = scenario.world().unwrap();
    let camera = scenario.true_camera();
    let start = scenario.initial_desired_from_camera().inverse() * world.desired_from_world;
    let scene = Scene::new(&world, &camera, &start);
    let params = scenario.render_params();
    let t = std::time::Instant::now();
    for _ in 0..20 { let _ = avs::sim::render::raster::radiance(&world, &camera, &start, &params); }
    println!("radiance {:?}", t.elapsed() / 20);
}
