// Shared parameters and layout of the PatternTrack clip-on module (millimetres).
//
// Assembly frame (every part's placement is computed here, in this frame):
//   X along the phone's width, to the right when the BACK of the phone faces you;
//   Y along the phone's length, towards the top edge; origin at the bottom-left
//   corner of the phone outline in that view;
//   Z normal to the back glass, Z = 0 on the glass, +Z outwards (the direction
//   the rear cameras, the LiDAR and the module camera look).
// Every part is modelled in its own print frame (flat face on the bed, Z up);
// the *_origin() functions below say where that frame sits in the assembly.
include <phones.scad>

// ---------------------------------------------------------------- selection
PHONE = "iphone-13-pro";   // one of the PHONES names (phones.scad)
CAMERA = "ov5647";         // "ov5647" (Camera v1.3 NoIR) | "imx296" (Global Shutter)
$fn = 40;                  // round-feature resolution (override with -D '$fn=..')

// ---------------------------------------------------------------- printing
fit = 0.3;         // clearance per side between a printed bore and a real part
wall = 2.0;        // general wall thickness
eps = 0.02;        // overlap that keeps booleans manifold

// ---------------------------------------------------------------- fasteners
// Thread-forming screws into PETG/ASA; pilot holes are blind.
m2_pilot_d = 1.8;
m2_clear_d = 2.4;
m2_head_d = 4.0;
m25_pilot_d = 2.2;
m25_clear_d = 2.8;
boss_d = 6.0;
boss_h = 3.0;      // height of every mounting boss above the clip's back plate

// ---------------------------------------------------------------- clip
clip_back_t = 2.0;     // back plate over the back glass
clip_wall = 2.0;       // side walls around the phone's edge
clip_lip_t = 1.4;      // lip over the front glass edge
clip_lip_w = 1.8;      // how far the lip reaches over the front glass
plateau_clear = 1.0;   // gap between the back-plate cut-out and the camera plateau
clip_tail = 3.0;       // back plate below the lowest part

// ---------------------------------------------------------------- Raspberry Pi Zero 2 W
// Raspberry Pi Zero 2 W mechanical drawing (Raspberry Pi Ltd product brief):
// board 65 x 30 mm, four M2.5 holes (2.75 mm) 3.5 mm from the edges, i.e. a
// 58 x 23 mm pattern. Port centres on the long edge from the SD-card end:
// mini-HDMI 12.4, USB (data/OTG) 41.4, PWR IN 54.0. CSI-2 22-pin 0.5 mm FPC
// connector on the short edge opposite the SD card.
pi_w = 65.0;
pi_h = 30.0;
pi_hole_inset = 3.5;
pi_pcb_t = 1.0;
pi_usb_x = 41.4;
pi_pwr_x = 54.0;
pi_standoff_h = 3.0;   // air gap under the board (the ribbon passes below the carrier, not here)
pi_margin = 3.0;       // carrier plate beyond the board edge
pi_tail = 14.0;        // carrier plate below the port edge (USB strain relief sits here)
carrier_t = 2.5;
// Pi-local positions (origin: board corner at the SD-card end of the port edge,
// x along the port edge, y towards the GPIO edge) of the carrier's fixing screws,
// kept clear of the ribbon path (see csi ribbon route in wiring.md).
carrier_screws = [[8.0, 6.0], [8.0, 24.0], [55.0, 2.0]];
// The USB strain relief spans both micro-USB plugs (USB data and PWR IN, 12.6 mm
// apart, only ~1.6 mm between their overmolds), with a screw outside each.
usb_clamp_screw_out = 9.0;  // screw distance outside the outer plug centres
usb_clamp_y = -8.0;         // Pi-local y of the USB clamp centre line
function usb_clamp_x() = (pi_usb_x + pi_pwr_x) / 2;                  // Pi-local
function usb_clamp_screw_dx() = (pi_pwr_x - pi_usb_x) / 2 + usb_clamp_screw_out;
function usb_channel_w() = (pi_pwr_x - pi_usb_x) + usb_overmold_w + 2 * fit;

// ---------------------------------------------------------------- camera boards
// Raspberry Pi Camera v1.3 (OV5647, NoIR variant): board 25 x 24 mm, four 2.2 mm
// holes on a 21 x 12.5 mm pattern 2 mm from the sides and the top edge
// (Raspberry Pi camera mechanical drawing). Lens centre 12.5 mm from the sides
// and 9.5 mm from the top edge, module 8.5 x 8.5 x 5.0 mm: [E] measured
// estimates, verify on the board. 15-pin 1 mm FPC connector at the bottom edge,
// taken to be on the back face [E]; the holder plate has a relief over that edge
// in case it is on the front.
// Raspberry Pi Global Shutter Camera (IMX296): board 38 x 38 mm, four M2.5 holes
// on a 30 x 30 mm pattern, lens axis at the board centre (Raspberry Pi product
// brief); lens-mount collar 31 mm across and lens barrel 30 mm: [E] for the
// 6 mm CS-mount lens, verify.
// Record (index: field): 0 name, 1 board w (along X), 2 board h (along Y),
//   3, 4 hole pattern w, h, 5, 6 hole pattern centre offset from the lens axis
//   (x, y; +y towards the board's top edge), 7 hole d, 8 lens axis distance to
//   the board's top (+Y) edge, 9 PCB thickness, 10 front clearance under the
//   holder plate, 11 module (OV5647) or lens-mount collar (IMX296) size,
//   12 module height above the PCB (OV5647) or lens front above the PCB
//   (IMX296 with the 6 mm CS lens, [E]), 13 filter diameter, 14 filter thickness,
//   15 lens barrel diameter the baffle cap slides over (IMX296 only, [E]).
CAMERAS = [
  ["ov5647", 25.0, 24.0, 21.0, 12.5, 0.0, 1.25, 2.2, 9.5, 1.0, 1.5, 8.5, 5.0, 12.5, 1.1, 0],
  ["imx296", 38.0, 38.0, 30.0, 30.0, 0.0, 0.0, 2.5, 19.0, 1.6, 2.0, 31.0, 38.0, 25.4, 1.1, 30.0],
];
function camera_record(name) =
  let (hits = [for (c = CAMERAS) if (c[0] == name) c])
  assert(len(hits) == 1, str("unknown camera '", name, "'"))
  hits[0];

// Optics (see ../filter-spec.md and ../filter_budget.py).
ov5647_half_diag_fov = 32.87;   // deg, 3.76 x 2.74 mm active area, f = 3.60 mm
imx296_half_diag_fov = 27.57;   // deg, 5.02 x 3.75 mm active area, f = 6.0 mm
baffle_margin_deg = 4.0;        // hood opens this much wider than the half field
// Entrance pupils: diameter f / N from the lens data; depth below the lens front [E].
ov5647_pupil_d = 1.24;          // 3.60 mm at f/2.9
ov5647_pupil_depth = 1.0;
imx296_pupil_d = 5.0;           // 6 mm at f/1.2
imx296_pupil_depth = 10.0;
lidar_half_field_deg = 27.5;    // half of the ~55 deg pattern field (docs/pattern.md)

// Camera holder (print frame: lens axis at X = Y = 0, Z = 0 on the clip's back plate).
fpc_relief = 5.0;               // slot in the holder plate over the connector edge of the board
holder_pcb_back_z = 4.0;        // room for the FPC connector and screw heads behind the PCB
holder_plate_t = 2.0;
holder_tab_l = 7.0;
holder_tab_w = 7.0;
holder_tab_t = 2.5;
ledge_t = 0.8;                  // aperture ledge between lens and filter
ledge_gap = 0.5;                // gap between the module top and the ledge
spigot_l = 2.0;                 // baffle spigot length inside the filter bore
hood_l = 2.0;                   // baffle hood length (kept short: LiDAR field, see echo)
hood_wall = 1.2;

cap_slide = 6.0;                // IMX296 baffle cap: length over the lens barrel
cap_lip_t = 1.2;                // IMX296 baffle cap: lip in front of the filter

function is_gs(c) = c[0] == "imx296";
function cam_holder_half_w(c) = c[1] / 2 + fit + wall;        // along X
function cam_holder_top(c) = c[8] + fit + wall;               // axis to +Y outer face
function cam_holder_bottom(c) = (c[2] - c[8]) + fit + wall;   // axis to -Y outer face
function cam_pcb_front_z(c) = holder_pcb_back_z + c[9];
function cam_plate_z(c) = cam_pcb_front_z(c) + c[10];         // underside of the holder plate
function cam_plate_top_z(c) = cam_plate_z(c) + holder_plate_t;
function cam_module_top_z(c) = cam_pcb_front_z(c) + c[12];    // OV5647 module top / IMX296 lens front
// OV5647: the filter sits on a ledge in the holder's filter boss.
function cam_ledge_z(c) = max(cam_module_top_z(c) + ledge_gap, cam_plate_top_z(c));
function cam_filter_z(c) = is_gs(c) ? cam_module_top_z(c) : cam_ledge_z(c) + ledge_t;
function cam_boss_top_z(c) = cam_filter_z(c) + c[14] + spigot_l;
function cam_boss_d(c) = c[13] + 2 * fit + 2 * 1.6;
// IMX296: the filter sits in a cap on the lens front.
function cap_outer_d(c) = c[15] + 2 * fit + 2 * wall;
function cap_top_z(c) = cam_filter_z(c) + c[14] + cap_lip_t;
// Z (holder frame) where the hood starts, and its rim radius.
function hood_base_z(c) = is_gs(c) ? cap_top_z(c) : cam_boss_top_z(c);
function hood_top_r(c) = c[13] / 2 - 1.0 + hood_l * tan(cam_half_fov(c) + baffle_margin_deg) + hood_wall;
function cam_tabs(c) = [[-(cam_holder_half_w(c) + holder_tab_l / 2 - eps), -2.5],
                        [cam_holder_half_w(c) + holder_tab_l / 2 - eps, -2.5]];
function cam_half_fov(c) = is_gs(c) ? imx296_half_diag_fov : ov5647_half_diag_fov;
// Where the optics sit in the holder frame, for the vignetting check in the tests.
function baffle_z(c) = is_gs(c) ? cam_filter_z(c) - cap_slide : cam_filter_z(c) + c[14];
module report_optics(c) {
  echo(PT_OPTICS = [["camera", c[0]], ["half_fov_deg", cam_half_fov(c)],
                    ["pupil_d", is_gs(c) ? imx296_pupil_d : ov5647_pupil_d],
                    ["pupil_z", cam_module_top_z(c) - (is_gs(c) ? imx296_pupil_depth : ov5647_pupil_depth)],
                    ["baffle_z", baffle_z(c)]]);
}
// Top edges of the module as [distance from the lens axis towards the LiDAR, Z in the holder frame].
function cam_top_edges(c) = concat(
  [[cam_holder_top(c), cam_plate_top_z(c)]],
  is_gs(c) ? [[cap_outer_d(c) / 2, cap_top_z(c)]] : [[cam_boss_d(c) / 2, cam_boss_top_z(c)]],
  [[hood_top_r(c), hood_base_z(c) + hood_l]]);

// ---------------------------------------------------------------- layout on a phone
// Phone record fields: see phones.scad.
function ph_w(p) = p[1];
function ph_h(p) = p[2];
function ph_t(p) = p[3];
function plateau_rect(p) = [p[5], p[2] - p[6] - p[8], p[7], p[8]];  // x, y, w, h (assembly XY)
function lidar_xy(p) = [p[11], p[2] - p[12]];
function back_top_z() = fit + clip_back_t;                           // Z of the back plate's outer face

// Camera axis: under the plateau at the LiDAR's X, as close to the LiDAR as the
// plateau allows, and moved further down only if the module would otherwise
// stand in the LiDAR's field (1 deg margin).
function lidar_window_z(p) = p[10];
function baseline_for_field(p, c) =
  max([for (q = cam_top_edges(c))
         p[13] / 2 + q[0] + (back_top_z() + q[1] - lidar_window_z(p)) * tan(lidar_half_field_deg + 1)]);
function cam_xy(p, c) =
  [p[11], min(plateau_rect(p)[1] - plateau_clear - cam_holder_top(c),
              lidar_xy(p)[1] - baseline_for_field(p, c))];
function baseline(p, c) = norm(lidar_xy(p) - cam_xy(p, c));
function csi_clamp_y(p, c) = cam_xy(p, c)[1] - cam_holder_bottom(c) - 6.0;
// Pi: right board edge 6 mm inside the phone's right edge (room for the ribbon's
// U-bend into the CSI connector), top of the carrier 6 mm below the CSI clamp.
function pi_origin(p, c) = [p[1] - 6.0 - pi_w, csi_clamp_y(p, c) - 6.0 - pi_margin - pi_h];
// The Pi rides on the clip when it fits above the Lightning port (4 mm kept
// free); otherwise (IMX296 with its long lens) the clip ends below the CSI
// clamp and the Pi carrier goes on the power bank with a longer ribbon.
function pi_on_clip(p, c) = pi_origin(p, c)[1] - pi_tail - clip_tail >= 4.0;
function clip_bottom_y(p, c) =
  pi_on_clip(p, c) ? pi_origin(p, c)[1] - pi_tail - clip_tail : csi_clamp_y(p, c) - 6.0;
function clip_len(p, c) = p[2] - clip_bottom_y(p, c);
// Camera ribbon path when the Pi rides on the clip: down from the camera's
// connector edge to the CSI connector's height, a 45 deg fold, along +X under
// the carrier to the board edge, then a U-bend (~10 mm) up through the notch and
// ~4 mm into the connector.
function ribbon_len(p, c) =
  (cam_xy(p, c)[1] - (c[2] - c[8])) - (pi_origin(p, c)[1] + pi_h / 2)
  + (pi_origin(p, c)[0] + pi_w - cam_xy(p, c)[0]) + 14.0;

// Mounting bosses on the clip, assembly XY.
function clip_bosses(p, c) = concat(
  [for (t = cam_tabs(c)) cam_xy(p, c) + t],
  [[cam_xy(p, c)[0] - 12.0, csi_clamp_y(p, c)], [cam_xy(p, c)[0] + 12.0, csi_clamp_y(p, c)]],
  pi_on_clip(p, c) ? [for (s = carrier_screws) pi_origin(p, c) + s] : []);

// Smallest angle, seen from the LiDAR window edge, between the LiDAR axis and the
// module's top edges. It must exceed the LiDAR's half field so the module does
// not shadow the projected pattern.
function lidar_clear_deg(p, c) =
  let (d = baseline(p, c) - p[13] / 2)
  min([for (q = cam_top_edges(c)) atan2(d - q[0], back_top_z() + q[1] - lidar_window_z(p))]);

// ---------------------------------------------------------------- helpers
module rounded_rect(w, h, r) {
  rr = min(r, w / 2 - eps, h / 2 - eps);
  translate([rr, rr]) offset(r = rr) square([w - 2 * rr, h - 2 * rr]);
}

module report_layout(p, c) {
  echo(PT_LAYOUT = [["phone", p[0]], ["camera", c[0]],
                    ["cam_xy", cam_xy(p, c)], ["lidar_xy", lidar_xy(p)],
                    ["baseline_mm", baseline(p, c)],
                    ["lidar_clear_deg", lidar_clear_deg(p, c)],
                    ["pi_on_clip", pi_on_clip(p, c)], ["pi_origin", pi_origin(p, c)],
                    ["clip_len", clip_len(p, c)], ["ribbon_len", pi_on_clip(p, c) ? ribbon_len(p, c) : "pi off the clip"]]);
  assert(cam_xy(p, c)[0] - cam_holder_half_w(c) - holder_tab_l > -clip_wall - fit,
         "camera holder tab leaves the clip");
}

// ---------------------------------------------------------------- strain relief
ribbon_w = 16.0;          // 15-pin 1 mm-pitch end of the 15-to-22 pin camera cable
ribbon_gap = 0.8;         // ribbon (~0.15-0.3 mm) plus 0.5 mm foam tape under the CSI clamp
csi_clamp_screw_dx = 12.0;
// Micro-USB plug overmold [E]: measure the cable in use.
usb_overmold_w = 11.0;
usb_overmold_t = 7.0;
usb_plug_z = 1.5;         // plug axis above the Pi's top copper [E]
usb_foam = 1.0;           // foam tape above and below the overmold
function pi_pcb_top_z() = carrier_t + pi_standoff_h + pi_pcb_t;   // Pi carrier frame
function usb_overmold_bottom_z() = pi_pcb_top_z() + usb_plug_z - usb_overmold_t / 2;
