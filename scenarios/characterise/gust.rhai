// Gust generator with the surfaces fixed at trim (paper §III-F, Figs. 7-8): the fin force
// oscillates with the flow angle at the fins. `hssv identify` turns its amplitude into the
// gust's flow-angle amplitude with the fitted fin lift slope.
describe("gust generator at 0.5, 1 and 2 Hz, surfaces fixed, open loop");
open_loop();
record_rate(200.0);

settle(1.0);
segment("gust 0.5 Hz");   gust_on(0.5);   hold(8.0);
segment("gust 1 Hz");     gust_on(1.0);   hold(6.0);
segment("gust 2 Hz");     gust_on(2.0);   hold(4.0);
gust_off();
segment("calm");          hold(1.0);
