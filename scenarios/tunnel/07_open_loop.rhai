// Card 7: open-loop characterisation of the cavitator: a staircase of commands on the
// held vehicle, no controller in the loop.
describe("Open loop: cavitator staircase −4° → 4°");
vehicle("tunnel-scale-2015");  tunnel_speed(4.39);
open_loop();
settle(1.0);
cav_staircase(deg(-4.0), deg(4.0), 5, 2.0);
cav_to(0.0);  hold(1.0);
report("cav_deflection_max_deg");
