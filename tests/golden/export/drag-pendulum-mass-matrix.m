% pendulum-with-drag: Cartesian pendulum with linear air drag (a non-conservative force)
% Exported by holocon 0.1.0 from drag-pendulum (holocon export --lang octave).
%
% The simple pendulum x^2 + y^2 = l^2 with a drag force -c*v on the bob, given as the generalized
% forces Q_x = -c*dot(x), Q_y = -c*dot(y) under `forces:`. They enter the equations as exp(mu*t)*Q_i,
% so drag (rate c/m) and the time parameter mu add up to one damping. The multiplier (the rod tension
% is -2*l*lambda_1) is that of the drag-free pendulum in the same state, because drag is perpendicular
% to the rod.
%
% Lagrangian L = (T - V) exp(mu t); equations of motion
%   d/dt dL/d(dot q) - dL/dq = exp(mu t) Q + sum_k lambda_k df_k/dq,
% constraints f_k(q, t) = 0 (index-1 form: J ddot(q) + c = 0).
%
% state (length 4): x, y, dot(x), dot(y)
% parameters p (length 4): m = 1.0, l = 1.0, c = 0.2, g = 9.81
%   m: mass of the bob [kg]
%   l: length of the rod [m]
%   c: drag coefficient [kg/s]
%   g: gravitational acceleration [m/s^2]
% mu: an argument (the file's value: 0.05)
% multipliers (length 1): lambda_1
%
% form: mass-matrix; at every call [M -J^T; J 0] [ddot(q); Lambda] = [F; -c] is solved
%   and lambda_k = Lambda_k exp(mu t). Valid at any state.
%
% source("FILE.m") (Octave: a script file defining functions); then rhs(t, state, mu, p),
% multipliers(t, state, mu, p) and [f, fdot] = residuals(t, state, p), with column vectors.
1;

function solution = linear_system(t, state, mu, p)
  % [ddot(q); Lambda]: the solution of [M -J^T; J 0] x = [F; -c].
    aug_matrix = zeros(3, 3);
    aug_rhs = zeros(3, 1);
    x = state(1);
    y = state(2);
    x_dot = state(3);
    y_dot = state(4);
    m = p(1);
    c = p(3);
    g = p(4);
    w0 = 2*x;
    w1 = 2*y;
    w2 = m.*mu;
    aug_matrix(1, 1) = m;
    aug_matrix(1, 3) = -w0;
    aug_matrix(2, 2) = m;
    aug_matrix(2, 3) = -w1;
    aug_matrix(3, 1) = w0;
    aug_matrix(3, 2) = w1;
    aug_rhs(1) = -c.*x_dot - w2.*x_dot;
    aug_rhs(2) = -c.*y_dot - g.*m - w2.*y_dot;
    aug_rhs(3) = -2*x_dot.^2 - 2*y_dot.^2;
    solution = aug_matrix \ aug_rhs;
end

function dstate = rhs(t, state, mu, p)
  % d(state)/dt = [dot(q); ddot(q)] at time t.
    solution = linear_system(t, state, mu, p);
    dstate = [state(3:4)(:); solution(1:2)];
end

function lam = multipliers(t, state, mu, p)
  % lambda_1..lambda_m at time t: Lambda_k exp(mu t).
    solution = linear_system(t, state, mu, p);
    lam = solution(3:3) * exp(mu * t);
end

function [pos_residual, vel_residual] = residuals(t, state, p)
  % (f_k(q, t), J dot(q) + df_k/dt): both vanish on the constraint manifold.
    pos_residual = zeros(1, 1);
    vel_residual = zeros(1, 1);
    x = state(1);
    y = state(2);
    x_dot = state(3);
    y_dot = state(4);
    l = p(2);
    pos_residual(1) = -l.^2 + x.^2 + y.^2;
    vel_residual(1) = 2*x.*x_dot + 2*y.*y_dot;
end
