//! The `scanservo` command line.
fn main() -> anyhow::Result<()> {
    let model = scanservo::kinematics::Model::iiwa14();
    let mut data = scanservo::kinematics::Data::new(&model);
    let flange = scanservo::kinematics::tip_pose(&model, &mut data, &[0.0; 7])?;
    println!("iiwa 14 flange at q = 0: {:?} m", flange.translation.vector.as_slice());
    Ok(())
}
