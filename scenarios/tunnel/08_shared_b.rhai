// Card 8b: the same library's step at another size and tolerance, at a lower speed.
describe("Shared library: a 1.5° checked step at 4 m/s");
import "tunnel" as tunnel;
tunnel::setup();
tunnel_speed(4.0);
tunnel::checked_step(1.5, 0.5);
