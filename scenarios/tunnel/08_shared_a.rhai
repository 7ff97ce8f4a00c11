// Card 8a: two cards share one library (scenarios/lib/tunnel.rhai): the same checked step.
describe("Shared library: a 3° checked step");
import "tunnel" as tunnel;
tunnel::setup();
tunnel::checked_step(3.0, 0.5);
