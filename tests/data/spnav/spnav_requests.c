/* A libspnav client that makes every kind of request libspnav 1.0 has, once each, then exits:
 * bench/capture_spnav_requests.py records the bytes it sends (the spnav fuzz target's seeds).
 *
 *   spnav_requests [--sens S]      S: also call spnav_sensitivity(S)
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <spnav.h>

int main(int argc, char **argv)
{
	char buf[256];
	unsigned int vend = 0, prod = 0;
	float svec[6] = {1, 1, 1, 0.5f, 0.5f, 0.5f};

	if(spnav_open() == -1) {
		fprintf(stderr, "spnav_open failed\n");
		return 1;
	}
	if(argc > 2 && strcmp(argv[1], "--sens") == 0) spnav_sensitivity(atof(argv[2]));
	printf("proto %d\n", spnav_protocol());
	if(spnav_protocol() >= 1) {
		spnav_client_name("arcball-hid fuzz seed client with a name longer than one chunk");
		spnav_evmask(SPNAV_EVMASK_MOTION | SPNAV_EVMASK_BUTTON | SPNAV_EVMASK_DEV);
		spnav_dev_name(buf, sizeof buf);
		spnav_dev_path(buf, sizeof buf);
		spnav_dev_axes();
		spnav_dev_buttons();
		spnav_dev_usbid(&vend, &prod);
		spnav_dev_type();
		spnav_cfg_set_sens(1.5f);
		spnav_cfg_get_sens();
		spnav_cfg_set_axis_sens(svec);
		spnav_cfg_get_axis_sens(svec);
		spnav_cfg_set_deadzone(2, 5);
		spnav_cfg_get_deadzone(2);
		spnav_cfg_set_invert(0x5);
		spnav_cfg_get_invert();
		spnav_cfg_set_axismap(1, 2);
		spnav_cfg_get_axismap(1);
		spnav_cfg_set_bnmap(0, 1);
		spnav_cfg_get_bnmap(0);
		spnav_cfg_set_bnaction(1, 2);
		spnav_cfg_get_bnaction(1);
		spnav_cfg_set_kbmap(1, 65);
		spnav_cfg_get_kbmap(1);
		spnav_cfg_set_swapyz(1);
		spnav_cfg_get_swapyz();
		spnav_cfg_set_led(1);
		spnav_cfg_get_led();
		spnav_cfg_set_grab(0);
		spnav_cfg_get_grab();
		spnav_cfg_set_serial("/dev/ttyS0");
		spnav_cfg_get_serial(buf, sizeof buf);
		spnav_cfg_save();
		spnav_cfg_restore();
		spnav_cfg_reset();
	}
	spnav_close();
	return 0;
}
