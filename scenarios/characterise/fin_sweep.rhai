// Open-loop fin characterisation on the static vehicle (paper §III-E, Fig. 6): sines from
// 0.25 to 2 Hz across the deflection range, then a staircase, gust off, cavitator at trim.
// On the strut the fin's angle of attack is its deflection: `hssv identify` fits C_L and C_D.
describe("fin deflection sweep: sines 0.25-2 Hz and a staircase, open loop");
open_loop();
record_rate(200.0);

settle(1.0);
segment("sine 0.25 Hz");  fin_sine(deg(9.0), 0.25, 2);
segment("sine 0.5 Hz");   fin_sine(deg(9.0), 0.5, 3);
segment("sine 1 Hz");     fin_sine(deg(9.0), 1.0, 4);
segment("sine 2 Hz");     fin_sine(deg(9.0), 2.0, 6);
segment("staircase");
fin_staircase(deg(-9.0), deg(9.0), 7, 1.0);
fin_staircase(deg(7.5), deg(-7.5), 6, 1.0);
fin_to(0.0);              hold(1.0);
