// Card 9: a rig card asking beyond the rig's ±15° pitch limit: `hssv check` refuses it
// (exit 2) at the pitch_to's line, before anything moves.
describe("Rig: a 20° step, beyond the rig's limit (refused)");
requires("rig");
backend("rig");
vehicle("tunnel-scale-2015");  controller("reference");  tunnel_speed(4.39);
settle(1.0);
pitch_to(deg(20.0));  hold(3.0);
