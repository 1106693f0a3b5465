//! Frames as Gymnasium's `render_mode="rgb_array"` draws them: a small 2-D rasteriser
//! with the primitives Gymnasium's pygame renderers call, in their pixel rules.
//!
//! Filled polygons, filled circles and horizontal and vertical lines follow SDL_gfx's
//! integer algorithms (pygame's `gfxdraw` is SDL_gfx), and `polygon`, `circle`, `line`
//! and `lines` pygame 2.5's own (`pygame.draw`), so they cover the same pixels;
//! the anti-aliased outlines (`aapolygon`, `aacircle`, `aalines`) are Wu-style
//! approximations of theirs and differ in the shade of edge pixels only. The tests in
//! `tests/render.rs` compare whole frames against Gymnasium's at fixed states and state
//! the tolerance.

/// One RGB frame, row by row from the top-left corner, 3 bytes per pixel (Gymnasium's
/// `rgb_array`: shape `(height, width, 3)`, `uint8`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Frame {
    /// Pixels per row.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// `height × width × 3` bytes.
    pub rgb: Vec<u8>,
}

impl Frame {
    /// The frame shrunk `factor` times in each direction, each pixel the mean of a
    /// `factor × factor` block (rounded; a partial block at an edge is dropped).
    pub fn downscale(&self, factor: usize) -> Frame {
        if factor <= 1 {
            return self.clone();
        }
        let (width, height) = (self.width / factor, self.height / factor);
        let mut rgb = Vec::with_capacity(width * height * 3);
        let n = (factor * factor) as u32;
        for y in 0..height {
            for x in 0..width {
                let mut sum = [0u32; 3];
                for dy in 0..factor {
                    let row = (y * factor + dy) * self.width;
                    for dx in 0..factor {
                        let i = (row + x * factor + dx) * 3;
                        for (total, &v) in sum.iter_mut().zip(&self.rgb[i..i + 3]) {
                            *total += u32::from(v);
                        }
                    }
                }
                rgb.extend(sum.map(|s| ((s + n / 2) / n) as u8));
            }
        }
        Frame { width, height, rgb }
    }

    /// Columns `x0 .. x0 + width` (clipped to the frame), every row.
    pub fn columns(&self, x0: usize, width: usize) -> Frame {
        let x0 = x0.min(self.width);
        let width = width.min(self.width - x0);
        let mut rgb = Vec::with_capacity(width * self.height * 3);
        for row in self.rgb.chunks_exact(self.width * 3) {
            rgb.extend_from_slice(&row[x0 * 3..(x0 + width) * 3]);
        }
        Frame {
            width,
            height: self.height,
            rgb,
        }
    }
}

/// An RGB colour.
pub type Rgb = (u8, u8, u8);

/// A drawing surface in pygame's coordinates (x right, y down, origin top-left);
/// Gymnasium's renderers draw with y up and flip the surface at the end
/// ([`Canvas::into_flipped`]).
#[derive(Clone, Debug)]
pub struct Canvas {
    frame: Frame,
}

impl Canvas {
    /// A `width × height` canvas filled with `background`.
    pub fn new(width: usize, height: usize, background: Rgb) -> Self {
        let mut rgb = Vec::with_capacity(width * height * 3);
        for _ in 0..width * height {
            rgb.extend([background.0, background.1, background.2]);
        }
        Self {
            frame: Frame { width, height, rgb },
        }
    }

    /// The frame as drawn.
    pub fn into_frame(self) -> Frame {
        self.frame
    }

    /// The frame flipped upside down (`pygame.transform.flip(surf, False, True)`).
    pub fn into_flipped(self) -> Frame {
        let Frame { width, height, rgb } = self.frame;
        let row = width * 3;
        let mut out = Vec::with_capacity(rgb.len());
        for y in (0..height).rev() {
            out.extend_from_slice(&rgb[y * row..(y + 1) * row]);
        }
        Frame {
            width,
            height,
            rgb: out,
        }
    }

    fn index(&self, x: i32, y: i32) -> Option<usize> {
        let (w, h) = (self.frame.width as i32, self.frame.height as i32);
        (x >= 0 && y >= 0 && x < w && y < h)
            .then(|| (y as usize * self.frame.width + x as usize) * 3)
    }

    /// Sets one pixel (clipped).
    pub fn pixel(&mut self, x: i32, y: i32, c: Rgb) {
        if let Some(i) = self.index(x, y) {
            self.frame.rgb[i..i + 3].copy_from_slice(&[c.0, c.1, c.2]);
        }
    }

    /// Blends `c` over one pixel with `alpha` of 255 (SDL_gfx's integer blend).
    pub fn blend(&mut self, x: i32, y: i32, c: Rgb, alpha: u32) {
        if alpha >= 255 {
            return self.pixel(x, y, c);
        }
        if let Some(i) = self.index(x, y) {
            let px = &mut self.frame.rgb[i..i + 3];
            for (d, s) in px.iter_mut().zip([c.0, c.1, c.2]) {
                let (d0, s0) = (i32::from(*d), i32::from(s));
                *d = (d0 + (((s0 - d0) * alpha as i32) >> 8)).clamp(0, 255) as u8;
            }
        }
    }

    /// The pixels `x1..=x2` of row `y` (either order; clipped).
    pub fn hline(&mut self, x1: i32, x2: i32, y: i32, c: Rgb) {
        let (a, b) = if x1 <= x2 { (x1, x2) } else { (x2, x1) };
        let w = self.frame.width as i32;
        if y < 0 || y >= self.frame.height as i32 || b < 0 || a >= w {
            return;
        }
        for x in a.max(0)..=b.min(w - 1) {
            self.pixel(x, y, c);
        }
    }

    /// The pixels `y1..=y2` of column `x` (either order; clipped).
    pub fn vline(&mut self, x: i32, y1: i32, y2: i32, c: Rgb) {
        let (a, b) = if y1 <= y2 { (y1, y2) } else { (y2, y1) };
        for y in a..=b {
            self.pixel(x, y, c);
        }
    }

    /// A one-pixel line, both ends included (`pygame.draw.line` at width 1: pygame's
    /// Bresenham over the end points truncated to integers).
    pub fn line(&mut self, (x1, y1): (f64, f64), (x2, y2): (f64, f64), c: Rgb) {
        let (mut x, mut y, x2, y2) = (x1 as i32, y1 as i32, x2 as i32, y2 as i32);
        let (dx, sx) = ((x2 - x).abs(), if x < x2 { 1 } else { -1 });
        let (dy, sy) = ((y2 - y).abs(), if y < y2 { 1 } else { -1 });
        let mut err = if dx > dy { dx } else { -dy } / 2;
        while x != x2 || y != y2 {
            self.pixel(x, y, c);
            let e2 = err;
            if e2 > -dx {
                err -= dy;
                x += sx;
            }
            if e2 < dy {
                err += dx;
                y += sy;
            }
        }
        self.pixel(x2, y2, c);
    }

    /// One-pixel lines through `points`, and back to the first when `closed`
    /// (`pygame.draw.lines` at width 1; `pygame.draw.polygon` with `width=1`).
    pub fn lines(&mut self, points: &[(f64, f64)], closed: bool, c: Rgb) {
        for pair in points.windows(2) {
            self.line(pair[0], pair[1], c);
        }
        if closed && points.len() > 2 {
            self.line(points[points.len() - 1], points[0], c);
        }
    }

    /// A filled polygon as `pygame.draw.polygon` draws it (width 0): the vertices
    /// truncated to integers, then pygame's triangle fill for three of them and its
    /// scanline fill (floor and ceil of the crossings in turn, horizontal edges drawn
    /// last) for more.
    pub fn polygon(&mut self, points: &[(f64, f64)], c: Rgb) {
        let vx: Vec<i32> = points.iter().map(|p| p.0 as i32).collect();
        let vy: Vec<i32> = points.iter().map(|p| p.1 as i32).collect();
        match points.len() {
            0..=2 => {}
            3 => self.fill_triangle([vx[0], vx[1], vx[2]], [vy[0], vy[1], vy[2]], c),
            _ => self.fill_polygon(&vx, &vy, c),
        }
    }

    /// pygame's `draw_filltri`.
    fn fill_triangle(&mut self, x: [i32; 3], y: [i32; 3], c: Rgb) {
        let (mut p0, mut p1, mut p2) = ((x[0], y[0]), (x[1], y[1]), (x[2], y[2]));
        if p1.1 < p0.1 {
            std::mem::swap(&mut p1, &mut p0);
        }
        if p2.1 < p1.1 {
            std::mem::swap(&mut p1, &mut p2);
            if p1.1 < p0.1 {
                std::mem::swap(&mut p1, &mut p0);
            }
        }
        if p0.1 == p1.1 && p1.1 == p2.1 && p0.0 == p1.0 && p1.0 != p2.0 {
            std::mem::swap(&mut p1, &mut p2);
        }
        let slope = |a: (i32, i32), b: (i32, i32)| {
            (f64::from(b.0 - a.0) / (f64::from(b.1 - a.1) + 1e-17)) as f32
        };
        let (d1, d2, d3) = (slope(p0, p2), slope(p0, p1), slope(p1, p2));
        for y in p0.1..=p2.1 {
            let x1 = p0.0 + ((y - p0.1) as f32 * d1) as i32;
            let x2 = if y < p1.1 {
                p0.0 + ((y - p0.1) as f32 * d2) as i32
            } else {
                p1.0 + ((y - p1.1) as f32 * d3) as i32
            };
            self.hline(x1, x2, y, c);
        }
    }

    /// pygame's `draw_fillpoly`.
    fn fill_polygon(&mut self, vx: &[i32], vy: &[i32], c: Rgb) {
        let n = vx.len();
        let (miny, maxy) = (
            *vy.iter().min().unwrap_or(&0),
            *vy.iter().max().unwrap_or(&0),
        );
        if miny == maxy {
            let (minx, maxx) = (
                *vx.iter().min().unwrap_or(&0),
                *vx.iter().max().unwrap_or(&0),
            );
            return self.hline(minx, maxx, miny, c);
        }
        let mut crossings = Vec::with_capacity(n);
        for y in miny..=maxy {
            crossings.clear();
            for i in 0..n {
                let previous = if i == 0 { n - 1 } else { i - 1 };
                let ((x1, y1), (x2, y2)) = match vy[previous].cmp(&vy[i]) {
                    std::cmp::Ordering::Less => ((vx[previous], vy[previous]), (vx[i], vy[i])),
                    std::cmp::Ordering::Greater => ((vx[i], vy[i]), (vx[previous], vy[previous])),
                    std::cmp::Ordering::Equal => continue,
                };
                if (y >= y1 && y < y2) || (y == maxy && y2 == maxy) {
                    let at = ((y - y1) * (x2 - x1)) as f32 / (y2 - y1) as f32;
                    let at = if crossings.len() % 2 == 0 {
                        at.floor()
                    } else {
                        at.ceil()
                    };
                    crossings.push(at as i32 + x1);
                }
            }
            crossings.sort_unstable();
            for pair in crossings.chunks_exact(2) {
                self.hline(pair[0], pair[1], y, c);
            }
        }
        for i in 0..n {
            let previous = if i == 0 { n - 1 } else { i - 1 };
            let y = vy[i];
            if miny < y && vy[previous] == y && y < maxy {
                self.hline(vx[i], vx[previous], y, c);
            }
        }
    }

    /// A filled circle as `pygame.draw.circle` draws it (width 0): centre and radius
    /// truncated to integers, pygame's midpoint spans; nothing below radius 1.
    pub fn circle(&mut self, (cx, cy): (f64, f64), radius: f64, c: Rgb) {
        let (x0, y0, radius) = (cx as i32, cy as i32, radius as i32);
        if radius < 1 {
            return;
        }
        let (mut f, mut ddf_x, mut ddf_y, mut x, mut y) = (1 - radius, 0, -2 * radius, 0, radius);
        while x < y {
            if f >= 0 {
                y -= 1;
                ddf_y += 2;
                f += ddf_y;
            }
            x += 1;
            ddf_x += 2;
            f += ddf_x + 1;
            if f >= 0 {
                self.hline(x0 - x, x0 + x - 1, y0 + y - 1, c);
                self.hline(x0 - x, x0 + x - 1, y0 - y, c);
            }
            self.hline(x0 - y, x0 + y - 1, y0 + x - 1, c);
            self.hline(x0 - y, x0 + y - 1, y0 - x, c);
        }
    }

    /// One anti-aliased line (`pygame.draw.aaline`).
    pub fn aaline(&mut self, a: (f64, f64), b: (f64, f64), c: Rgb) {
        self.pg_aaline((a.0 as f32, a.1 as f32), (b.0 as f32, b.1 as f32), c);
    }

    /// A filled polygon (`gfxdraw.filled_polygon`): SDL_gfx's scanline fill over the
    /// vertices truncated to integers, its 16.16 fixed-point edge crossings and rounding.
    pub fn filled_polygon(&mut self, points: &[(f64, f64)], c: Rgb) {
        if points.len() < 3 {
            return;
        }
        let vx: Vec<i32> = points.iter().map(|p| p.0 as i32).collect();
        let vy: Vec<i32> = points.iter().map(|p| p.1 as i32).collect();
        let n = points.len();
        let (mut miny, mut maxy) = (vy[0], vy[0]);
        for &y in &vy[1..] {
            // SDL_gfx's `else if`: kept, it decides nothing for a bound it skips.
            if y < miny {
                miny = y;
            } else if y > maxy {
                maxy = y;
            }
        }
        let mut ints = Vec::with_capacity(n);
        for y in miny..=maxy {
            ints.clear();
            for i in 0..n {
                let (i1, i2) = if i == 0 { (n - 1, 0) } else { (i - 1, i) };
                let (y1, y2, x1, x2) = match vy[i1].cmp(&vy[i2]) {
                    std::cmp::Ordering::Less => (vy[i1], vy[i2], vx[i1], vx[i2]),
                    std::cmp::Ordering::Greater => (vy[i2], vy[i1], vx[i2], vx[i1]),
                    std::cmp::Ordering::Equal => continue,
                };
                if (y >= y1 && y < y2) || (y == maxy && y > y1 && y <= y2) {
                    ints.push((65536 * (y - y1)) / (y2 - y1) * (x2 - x1) + 65536 * x1);
                }
            }
            ints.sort_unstable();
            for pair in ints.chunks_exact(2) {
                let xa = pair[0] + 1;
                let xa = (xa >> 16) + ((xa & 32768) >> 15);
                let xb = pair[1] - 1;
                let xb = (xb >> 16) + ((xb & 32768) >> 15);
                self.hline(xa, xb, y, c);
            }
        }
    }

    /// An anti-aliased polygon outline (`gfxdraw.aapolygon`): SDL_gfx's Wu lines
    /// between the truncated vertices, each without its end point.
    pub fn aapolygon(&mut self, points: &[(f64, f64)], c: Rgb) {
        let v: Vec<(i32, i32)> = points.iter().map(|p| (p.0 as i32, p.1 as i32)).collect();
        for i in 0..v.len() {
            let (a, b) = (v[i], v[(i + 1) % v.len()]);
            self.gfx_aaline(a, b, c, false);
        }
    }

    /// SDL_gfx's `_aalineColor`: Wu's line with 8-bit weights.
    fn gfx_aaline(&mut self, (x1, y1): (i32, i32), (x2, y2): (i32, i32), c: Rgb, endpoint: bool) {
        let (mut xx0, mut yy0, mut xx1, mut yy1) = (x1, y1, x2, y2);
        if yy0 > yy1 {
            std::mem::swap(&mut xx0, &mut xx1);
            std::mem::swap(&mut yy0, &mut yy1);
        }
        let mut dx = xx1 - xx0;
        let mut dy = yy1 - yy0;
        let xdir = if dx >= 0 { 1 } else { -1 };
        dx = dx.abs();
        if dx == 0 {
            if endpoint || dy == 0 {
                return self.vline(x1, y1, y2, c);
            }
            return self.vline(x1, yy0, yy0 + dy - 1, c);
        }
        if dy == 0 {
            if endpoint {
                return self.hline(x1, x2, y1, c);
            }
            return self.hline(xx0, xx0 + xdir * (dx - 1), y1, c);
        }
        self.pixel(x1, y1, c);
        let mut erracc: u32 = 0;
        if dy > dx {
            let erradj = (((dx as u32) << 16) / (dy as u32)) << 16;
            let mut x0pxdir = xx0 + xdir;
            loop {
                dy -= 1;
                if dy == 0 {
                    break;
                }
                let before = erracc;
                erracc = erracc.wrapping_add(erradj);
                if erracc <= before {
                    xx0 = x0pxdir;
                    x0pxdir += xdir;
                }
                yy0 += 1;
                let wgt = (erracc >> 24) & 255;
                self.blend(xx0, yy0, c, (255 * (255 - wgt)) >> 8);
                self.blend(x0pxdir, yy0, c, (255 * wgt) >> 8);
            }
        } else {
            let erradj = (((dy as u32) << 16) / (dx as u32)) << 16;
            let mut y0p1 = yy0 + 1;
            loop {
                dx -= 1;
                if dx == 0 {
                    break;
                }
                let before = erracc;
                erracc = erracc.wrapping_add(erradj);
                if erracc <= before {
                    yy0 = y0p1;
                    y0p1 += 1;
                }
                xx0 += xdir;
                let wgt = (erracc >> 24) & 255;
                self.blend(xx0, yy0, c, (255 * (255 - wgt)) >> 8);
                self.blend(xx0, y0p1, c, (255 * wgt) >> 8);
            }
        }
        if endpoint {
            self.pixel(x2, y2, c);
        }
    }

    /// Anti-aliased connected lines through `points` (`pygame.draw.aalines`, open):
    /// pygame's own float Wu line, segment by segment.
    pub fn aalines(&mut self, points: &[(f64, f64)], c: Rgb) {
        for pair in points.windows(2) {
            let (a, b) = (pair[0], pair[1]);
            self.pg_aaline((a.0 as f32, a.1 as f32), (b.0 as f32, b.1 as f32), c);
        }
    }

    /// Blends `c` over (x, y) with `brightness` in [0, 1] as pygame's
    /// `get_antialiased_color` does (float weights, truncated).
    fn pg_blend(&mut self, x: i32, y: i32, c: Rgb, brightness: f32) {
        if let Some(i) = self.index(x, y) {
            let px = &mut self.frame.rgb[i..i + 3];
            for (d, s) in px.iter_mut().zip([c.0, c.1, c.2]) {
                *d = (brightness * f32::from(s) + (1.0 - brightness) * f32::from(*d)) as u8;
            }
        }
    }

    /// pygame 2's `draw_aaline` (blend on, float endpoints), clipped one pixel wide.
    fn pg_aaline(&mut self, (mut fx, mut fy): (f32, f32), (mut tx, mut ty): (f32, f32), c: Rgb) {
        let (mut dx, mut dy) = (tx - fx, ty - fy);
        if dx.abs() < 0.0001 && dy.abs() < 0.0001 {
            let (x, y) = ((fx + 0.5).floor() as i32, (fy + 0.5).floor() as i32);
            return self.pg_blend(x, y, c, 1.0);
        }
        let (mut cl, mut cr) = (-1.0f32, self.frame.width as f32);
        let (mut ct, mut cb) = (-1.0f32, self.frame.height as f32);
        let steep = dx.abs() < dy.abs();
        if steep {
            std::mem::swap(&mut fx, &mut fy);
            std::mem::swap(&mut tx, &mut ty);
            std::mem::swap(&mut dx, &mut dy);
            std::mem::swap(&mut cl, &mut ct);
            std::mem::swap(&mut cr, &mut cb);
        }
        if dx < 0.0 {
            std::mem::swap(&mut fx, &mut tx);
            std::mem::swap(&mut fy, &mut ty);
            dx = -dx;
            dy = -dy;
        }
        if tx <= cl || fx >= cr {
            return;
        }
        let gradient = dy / dx;
        if fx < cl {
            fy += gradient * (cl - fx);
            fx = cl;
        }
        if tx > cr {
            ty += gradient * (cr - tx);
            tx = cr;
        }
        if gradient > 0.0 {
            if ty <= ct || fy >= cb {
                return;
            }
            if fy < ct {
                fx += (ct - fy) / gradient;
                fy = ct;
            }
            if ty > cb {
                tx += (cb - ty) / gradient;
                ty = cb;
            }
        } else {
            if fy <= ct || ty >= cb {
                return;
            }
            if ty < ct {
                tx += (ct - ty) / gradient;
                ty = ct;
            }
            if fy > cb {
                fx += (cb - fy) / gradient;
                fy = cb;
            }
        }
        fy += 1.0;
        ty += 1.0;
        let put = |canvas: &mut Self, x: i32, y: i32, b: f32| {
            if steep {
                canvas.pg_blend(y, x, c, b);
            } else {
                canvas.pg_blend(x, y, c, b);
            }
        };
        // The two end pixels, weighted by how much of them the line covers.
        let mut x_start = fx as i32;
        let y_end = fy + gradient * (x_start as f32 - fx);
        let mut intersect = y_end;
        if tx > cl + 1.0 {
            let gap = 1.0 + x_start as f32 - fx;
            let brightness = y_end - (y_end as i32) as f32;
            let y = y_end as i32;
            if (y as f32) < y_end {
                put(self, x_start, y, brightness * gap);
            }
            put(self, x_start, y - 1, (1.0 - brightness) * gap);
            intersect += gradient;
            x_start += 1;
        }
        let x_end = tx.ceil() as i32;
        if fx < cr - 1.0 {
            let y_end = ty + gradient * (x_end as f32 - tx);
            let gap = 1.0 - x_end as f32 + tx;
            let brightness = y_end - (y_end as i32) as f32;
            let y = y_end as i32;
            if (y as f32) < y_end {
                put(self, x_end, y, brightness * gap);
            }
            put(self, x_end, y - 1, (1.0 - brightness) * gap);
        }
        for x in x_start..x_end {
            let y = intersect as i32;
            let brightness = 1.0 - intersect + y as f32;
            put(self, x, y - 1, brightness);
            if (y as f32) < intersect {
                put(self, x, y, 1.0 - brightness);
            }
            intersect += gradient;
        }
    }

    /// A filled circle (`gfxdraw.filled_circle`): SDL_gfx's midpoint spans.
    pub fn filled_circle(&mut self, x: i32, y: i32, rad: i32, c: Rgb) {
        if rad < 0 {
            return;
        }
        if rad == 0 {
            return self.pixel(x, y, c);
        }
        let (mut cx, mut cy) = (0i32, rad);
        let (mut ocx, mut ocy) = (-1i32, -1i32);
        let (mut df, mut d_e, mut d_se) = (1 - rad, 3, -2 * rad + 5);
        loop {
            let (xpcx, xmcx, xpcy, xmcy) = (x + cx, x - cx, x + cy, x - cy);
            if ocy != cy {
                if cy > 0 {
                    self.hline(xmcx, xpcx, y + cy, c);
                    self.hline(xmcx, xpcx, y - cy, c);
                } else {
                    self.hline(xmcx, xpcx, y, c);
                }
                ocy = cy;
            }
            if ocx != cx {
                if cx != cy {
                    if cx > 0 {
                        self.hline(xmcy, xpcy, y - cx, c);
                        self.hline(xmcy, xpcy, y + cx, c);
                    } else {
                        self.hline(xmcy, xpcy, y, c);
                    }
                }
                ocx = cx;
            }
            if df < 0 {
                df += d_e;
                d_e += 2;
                d_se += 2;
            } else {
                df += d_se;
                d_e += 2;
                d_se += 4;
                cy -= 1;
            }
            cx += 1;
            if cx > cy {
                break;
            }
        }
    }

    /// An anti-aliased circle outline (`gfxdraw.aacircle`): each pixel within one of
    /// the radius shaded by its distance from it.
    pub fn aacircle(&mut self, x: i32, y: i32, rad: i32, c: Rgb) {
        let r = f64::from(rad);
        for py in (y - rad - 1)..=(y + rad + 1) {
            for px in (x - rad - 1)..=(x + rad + 1) {
                let d = f64::from(px - x).hypot(f64::from(py - y));
                let coverage = 1.0 - (d - r).abs();
                if coverage > 0.0 {
                    self.blend(px, py, c, (coverage * 255.0) as u32);
                }
            }
        }
    }
}

/// `(x, y)` rotated by `angle` radians counter-clockwise (`pygame.math.Vector2.rotate_rad`).
pub fn rotate((x, y): (f64, f64), angle: f64) -> (f64, f64) {
    let (s, c) = angle.sin_cos();
    (x * c - y * s, x * s + y * c)
}
