// Open-loop cavitator characterisation on the static vehicle (paper §III-D, Fig. 5; §V-A):
// sines from 0.25 to 2 Hz across the deflection range, then a staircase, gust off, fin at
// trim. `hssv identify` fits C_X(δc), C_Z(δc) and the servo's ARX model from the recording.
describe("cavitator deflection sweep: sines 0.25-2 Hz and a staircase, open loop");
open_loop();
record_rate(200.0);

settle(1.0);
segment("sine 0.25 Hz");  cav_sine(deg(9.0), 0.25, 2);    // 8 s
segment("sine 0.5 Hz");   cav_sine(deg(9.0), 0.5, 3);     // 6 s
segment("sine 1 Hz");     cav_sine(deg(9.0), 1.0, 4);     // 4 s
segment("sine 2 Hz");     cav_sine(deg(9.0), 2.0, 6);     // 3 s
segment("staircase");
cav_staircase(deg(-9.0), deg(9.0), 7, 1.0);                // -9°, -6°, ... 9°: 7 s
cav_staircase(deg(7.5), deg(-7.5), 6, 1.0);                // back down between the levels
cav_to(0.0);              hold(1.0);
