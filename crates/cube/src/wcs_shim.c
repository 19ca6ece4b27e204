/* SPDX-License-Identifier: GPL-3.0-or-later */
/* The one place that calls wcslib (Debian's wcslib-dev, the library casacore and so CARTA use):
 * parses a header with wcspih, takes the primary WCS (alternates are ignored), lets wcsset
 * turn CDi_j or CROTAn into PCi_j as the FITS standard defines, and copies out the linear part
 * and the axis facts the cube crate reports. A flat struct of plain numbers crosses to Rust, so
 * no wcslib struct layout has to be mirrored there. */
#include <stdio.h>
#include <string.h>
#include <wcslib/wcs.h>
#include <wcslib/wcserr.h>
#include <wcslib/wcsfix.h>
#include <wcslib/wcshdr.h>

#define CVOL_WCS_AXES 4

struct cvol_linear_wcs {
    int naxis;
    double crpix[CVOL_WCS_AXES], crval[CVOL_WCS_AXES], cdelt[CVOL_WCS_AXES];
    double pc[CVOL_WCS_AXES * CVOL_WCS_AXES]; /* row-major: pc[i * naxis + j] = PCi_j */
    char ctype[CVOL_WCS_AXES][72], cunit[CVOL_WCS_AXES][72];
    int from_cd;        /* the header gave CDi_j (and no PCi_j) */
    int from_crota;     /* the header gave CROTAn (and neither PCi_j nor CDi_j) */
    int lng, lat, spec; /* 0-based axis indices, -1 when absent */
    double restfrq, restwav;
    char specsys[72];
    char message[256];
};

/* Parses `header` with wcspih and readies its primary WCS with the fixes astropy applies too
 * (WCS(header) calls wcsfix: non-standard units such as 'DEGREE' or 'HZ', old date and spectral
 * keywords, degenerate CD rows; each fix that does not apply reports so and changes nothing;
 * only safe unit translations, ctrl 0, as astropy by default) and wcsset. Returns the primary
 * WCS (inside `*all`, which the caller frees with wcsvfree(nwcs, all) whenever it is set), with
 * `*altlin` saying which linear form the header used; or NULL with `*status` 1 when the header
 * has none, -1 when wcslib refused it (`message`). */
static struct wcsprm* primary_wcs(
    char* header, int ncards, struct wcsprm** all, int* nwcs, int* altlin, int* status, char* message, int message_size) {
    int nreject = 0;
    *all = NULL;
    *nwcs = 0;
    int parsed = wcspih(header, ncards, WCSHDR_all, 0, &nreject, nwcs, all);
    if (parsed) {
        snprintf(message, message_size, "wcspih: %s", wcshdr_errmsg[parsed]);
        *status = -1;
        return NULL;
    }
    struct wcsprm* primary = NULL;
    for (int i = 0; i < *nwcs; i++) {
        if ((*all)[i].alt[0] == ' ' || (*all)[i].alt[0] == '\0')
            primary = &(*all)[i];
    }
    if (!primary) {
        *status = 1;
        return NULL;
    }
    /* Which linear form the header gave, before the fixes and wcsset turn it into PCi_j. */
    *altlin = primary->altlin;
    int fixes[NWCSFIX];
    wcsfix(0, NULL, primary, fixes);
    int set = wcsset(primary);
    if (set) {
        snprintf(message, message_size, "wcsset: %s", primary->err ? primary->err->msg : wcs_errmsg[set]);
        *status = -1;
        return NULL;
    }
    *status = 0;
    return primary;
}

/* 0: `out` filled; 1: the header has no primary WCS; -1: wcslib refused it (`out->message`). */
int cvol_wcs_read(char* header, int ncards, struct cvol_linear_wcs* out) {
    int nwcs = 0, status = 0, altlin = 0;
    struct wcsprm* wcs = NULL;
    memset(out, 0, sizeof *out);
    struct wcsprm* primary = primary_wcs(header, ncards, &wcs, &nwcs, &altlin, &status, out->message, sizeof out->message);
    if (!primary) {
        if (wcs)
            wcsvfree(&nwcs, &wcs);
        return status;
    }
    int naxis = primary->naxis < CVOL_WCS_AXES ? primary->naxis : CVOL_WCS_AXES;
    out->naxis = naxis;
    for (int i = 0; i < naxis; i++) {
        out->crpix[i] = primary->crpix[i];
        out->crval[i] = primary->crval[i];
        out->cdelt[i] = primary->cdelt[i];
        for (int j = 0; j < naxis; j++)
            out->pc[i * naxis + j] = primary->pc[i * primary->naxis + j];
        snprintf(out->ctype[i], sizeof out->ctype[i], "%s", primary->ctype[i]);
        snprintf(out->cunit[i], sizeof out->cunit[i], "%s", primary->cunit[i]);
    }
    out->from_cd = (altlin & 2) && !(altlin & 1);
    out->from_crota = (altlin & 4) && !(altlin & 3);
    out->lng = primary->lng;
    out->lat = primary->lat;
    out->spec = primary->spec;
    out->restfrq = primary->restfrq;
    out->restwav = primary->restwav;
    snprintf(out->specsys, sizeof out->specsys, "%s", primary->specsys);
    wcsvfree(&nwcs, &wcs);
    return 0;
}

/* Converts `npoints` points between 1-based pixel coordinates and world coordinates through the
 * header's primary WCS, every axis of it (`naxis` values per point, FITS order), as wcslib's
 * wcsp2s (`to_world` nonzero) or wcss2p does. World values are in wcslib's units after wcsset:
 * degrees on celestial axes, SI on spectral ones (the names and units are copied into `ctype`
 * and `cunit`). `point_status[i]` is 0 for a point converted, else wcslib's reason for it (a
 * world point off the projection, a pixel off the sky), its text in `message` for the first such
 * point. Returns 0, or 1 when the header has no primary WCS, or -1 when wcslib refused the header
 * or its axis count differs from `naxis` (`message`). */
int cvol_wcs_convert(char* header, int ncards, int naxis, int to_world, int npoints, const double* in, double* out, int* point_status,
    char ctype[][72], char cunit[][72], char* message, int message_size) {
    int nwcs = 0, status = 0, altlin = 0;
    struct wcsprm* wcs = NULL;
    message[0] = '\0';
    struct wcsprm* primary = primary_wcs(header, ncards, &wcs, &nwcs, &altlin, &status, message, message_size);
    if (!primary) {
        if (wcs)
            wcsvfree(&nwcs, &wcs);
        return status;
    }
    if (primary->naxis != naxis || naxis > CVOL_WCS_AXES) {
        snprintf(message, message_size, "the WCS has %d axes, the image %d", primary->naxis, naxis);
        wcsvfree(&nwcs, &wcs);
        return -1;
    }
    for (int i = 0; i < naxis; i++) {
        snprintf(ctype[i], 72, "%s", primary->ctype[i]);
        snprintf(cunit[i], 72, "%s", primary->cunit[i]);
    }
    /* One point at a time: wcslib's status for a batch is that of its worst point, and its error
     * message that of the last; per point, each failure keeps its own reason. */
    double imgcrd[CVOL_WCS_AXES], phi, theta;
    for (int p = 0; p < npoints; p++) {
        const double* from = in + (size_t)p * naxis;
        double* to = out + (size_t)p * naxis;
        int stat = 0;
        status = to_world ? wcsp2s(primary, 1, naxis, from, imgcrd, &phi, &theta, to, &stat)
                          : wcss2p(primary, 1, naxis, from, &phi, &theta, imgcrd, to, &stat);
        point_status[p] = status;
        if (status && message[0] == '\0') {
            snprintf(message, message_size, "%s", primary->err ? primary->err->msg : wcs_errmsg[status]);
        }
        if (status)
            wcserr_clear(&primary->err);
    }
    wcsvfree(&nwcs, &wcs);
    return 0;
}

/* wcslib's text for a status of wcsp2s or wcss2p. */
const char* cvol_wcs_status_text(int status) {
    return status > 0 && status <= WCSERR_BAD_WORLD_COORD ? wcs_errmsg[status] : "unknown wcslib status";
}
